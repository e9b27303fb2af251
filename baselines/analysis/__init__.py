"""Linear analysis of the cascade controller on the linear EMS model (docs/model.md §4, §7).

Every figure is available for one design (:func:`analyse`, which uses
python-control where it fits) and batched over a leading design axis
(``gains`` of shape ``(P, 5)``, order :data:`baselines.controllers.GAIN_FIELDS`)
for the tuner: :func:`stochastic_rms_batch`, :func:`noise_rms_batch`,
:func:`sensor_noise_rms_batch`, :func:`margins_batch`,
:func:`deterministic_batch`, :func:`poles_batch`, :func:`figures_batch`.
``time="discrete"`` (default) analyses the plant ZOH-discretised at ``dt``
with the very controller that runs
(:func:`baselines.controllers.discrete_coefficients`); ``time="continuous"``
the continuous design.

**Closed loop.** State ``X = [i, zdot, gap_dev, x_a, x_i]`` (plant, PA state,
PI integrator). Inputs: rail velocity ``zt_dot`` and sensor noise
``[n_gap, n_flux]``; the controller sees ``gap_dev + n_gap`` and
``b + n_flux`` with ``b = K_i i - K_g gap_dev``. The acceleration is
``zddot = A[1, :] x`` (no feedthrough from ``zt_dot``).

**Stochastic RMS** (rough track, white rail velocity of intensity ``q``):
continuous ``A P + P A' + q B_w B_w' = 0``; discrete (what the env does: each
sample ``N(0, q/dt)`` held over the step) ``P = A P A' + (q/dt) B_w B_w'``.

**Control noise** ``u_noise_rms``: RMS of ``u - u_o`` from white gap and flux
sensor noise of per-sample std ``sigma`` (:class:`maglev_gym.sensors.SensorSpec`)
alone. Discrete: ``P = A P A' + B_n S B_n'``, ``var u = C_u P C_u' + D_n S D_n'``
(``S = diag(sigma^2)``). The controller has direct feedthrough, so in continuous
time white noise would give infinite variance: the continuous figure uses
intensity ``S dt`` for the state part and the band-limited (per-sample)
``D_n S D_n'`` for the direct part. :func:`sensor_noise_rms_batch` gives all
four RMS (``zddot``, ``i``, true gap, ``u``) under that noise, ``u_noise_rms``
being its ``u_rms``; with ``track=`` the rail velocity drives the loop too, in
the same Lyapunov equation (independent inputs).

**Loops.**
* Outer (gap) loop: broken at the gap measurement, inner flux loop closed:
  ``L_o = -PA * G_gap/u * C_PI / (1 + C_PI G_b/u)``. Phase margin and gain
  crossover as ``control.stability_margins`` (minimum ``|PM|`` over gain
  crossovers).
* Gain margins, by what they mean: with the loop gain scaled by ``k``
  (``1 + k L_o = 0``), ``gm_upper`` is the smallest ``k > 1`` and ``gm_lower``
  the largest ``k < 1`` at which a closed-loop pole crosses the stability
  boundary (imaginary axis / unit circle); ``inf`` / ``0`` where there is
  none, ``nan`` for a design that is unstable at ``k = 1``. The outer loop is
  conditionally stable (open-loop unstable plant), so it has both; there is
  no single "the" gain margin, and none is reported. :func:`margins_batch`
  finds them at the phase crossovers (``L_o`` real and negative, ``k = 1/|L_o|``);
  :func:`gain_margins_scan` (the reference) by scanning the closed-loop poles
  over ``k``.
* Inner (flux) loop: broken at the flux measurement. ``inner_hold="open"``
  (default): outer loop open (``b_ref`` held at ``B_o``, carriage free),
  ``L_i = C_PI G_b/u``; ``"closed"``: outer loop closed,
  ``L_i = C_PI G_b/u / (1 - C_PI PA G_gap/u)``; ``"gap_fixed"``: carriage held
  at the nominal gap, ``L_i = C_PI K_i/(d s + R)``.
* Bandwidths: gain crossover frequency of the loop (``"crossover"``; the
  crossover of minimum ``|PM|`` when there are several) and the closed-loop
  -3 dB bandwidth of ``T = L/(1+L)``, defined as the **highest** frequency at
  which ``|T|`` crosses ``1/sqrt(2)`` from above (Skogestad's ``w_BT``; the
  free-carriage ``G_b/u`` has a double zero at ``s = 0`` so ``T`` has no unit
  DC gain to measure 3 dB from), in rad/s and Hz.

**Deterministic response** (gradient S-curve, discrete at ``dt``): rail
velocity held per step at its exact mean over the step (Simpson), as the env
does. Figures: peak ``|gap_dev|`` [m], peak ``|u - u_o|`` [V], settling time
[s]: the time, **measured from the start of the gradient transition**, after
which ``|gap_dev|`` stays within ``settle_frac`` (default 2 %) of its peak;
``settling_time_after_transition`` measures the same from the end of the
transition (when the rail acceleration is back to zero).

**Requirements** (docs/model.md §7, source Table I): :class:`Requirements`
holds the limits, :func:`check_requirements` compares the figures of
:func:`analyse` or :func:`figures_batch` to them (elementwise on batches).

**Modules** (the package re-exports their names, the private ones that
other modules and the tests use included):
:mod:`baselines.analysis.common` (:class:`AnalysisError`, :data:`TIMES`,
:data:`TWO_PI`, the default tracks),
:mod:`baselines.analysis.plant` (:class:`PlantModel`, :func:`plant_model`),
:mod:`baselines.analysis.closed_loop` (:class:`ClosedLoop`,
:func:`closed_loop`, :func:`closed_loop_ss`, :func:`poles_batch`),
:mod:`baselines.analysis.lyapunov` (:func:`lyap_batch`, the stochastic and
sensor-noise RMS), :mod:`baselines.analysis.frequency` (the loops, margins,
crossovers and bandwidths, batched and the python-control reference:
:func:`margins_batch`, :func:`loop_tfs`, :func:`gain_margins_scan`),
:mod:`baselines.analysis.deterministic` (:func:`deterministic_batch`),
:mod:`baselines.analysis.figures` (:func:`figures_batch`, :func:`analyse`),
:mod:`baselines.analysis.requirements` (:class:`Requirements`,
:func:`check_requirements`).
"""

# the names of __all__, and the constants TWO_PI and INNER_HOLDS
from baselines.analysis.closed_loop import ClosedLoop, closed_loop, closed_loop_ss, poles_batch
from baselines.analysis.common import (
    DEFAULT_DETERMINISTIC_TRACK,
    DEFAULT_STOCHASTIC_TRACK,
    TIMES,
    AnalysisError,
)
from baselines.analysis.common import TWO_PI as TWO_PI
from baselines.analysis.deterministic import deterministic_batch
from baselines.analysis.figures import analyse, figures_batch
from baselines.analysis.frequency import INNER_HOLDS as INNER_HOLDS
from baselines.analysis.frequency import gain_margins_scan, loop_tfs, margins_batch
from baselines.analysis.integral import (
    closed_loop_integral,
    closed_loop_integral_ss,
    deterministic_integral_batch,
    figures_integral_batch,
    loop_tfs_integral,
    margins_integral_batch,
    poles_integral_batch,
    sensor_noise_rms_integral_batch,
    stochastic_rms_integral_batch,
)
from baselines.analysis.lyapunov import (
    lyap_batch,
    noise_rms_batch,
    sensor_noise_rms_batch,
    stochastic_rms_batch,
)
from baselines.analysis.plant import PlantModel, plant_model
from baselines.analysis.requirements import Requirements, check_requirements
from maglev_gym.track import transition_end

__all__ = [
    "AnalysisError",
    "TIMES",
    "PlantModel",
    "ClosedLoop",
    "plant_model",
    "closed_loop",
    "closed_loop_ss",
    "loop_tfs",
    "poles_batch",
    "lyap_batch",
    "stochastic_rms_batch",
    "noise_rms_batch",
    "sensor_noise_rms_batch",
    "margins_batch",
    "gain_margins_scan",
    "deterministic_batch",
    "transition_end",
    "figures_batch",
    "analyse",
    "Requirements",
    "check_requirements",
    "DEFAULT_STOCHASTIC_TRACK",
    "DEFAULT_DETERMINISTIC_TRACK",
    "closed_loop_integral",
    "closed_loop_integral_ss",
    "poles_integral_batch",
    "stochastic_rms_integral_batch",
    "sensor_noise_rms_integral_batch",
    "margins_integral_batch",
    "deterministic_integral_batch",
    "figures_integral_batch",
    "loop_tfs_integral",
]
