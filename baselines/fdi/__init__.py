"""Fault detection, isolation and voting for the gap sensor (docs/model.md §8.3, §8.4).

The fault-tolerant controller of the source: three gap signals, residuals
between them, and a vote that drops the gap sensor once it is isolated.

**Signals** (absolute gaps [m], per env, every control step):

* ``gap_measured`` ``g_m``: the gap sensor, ``obs[:, 0]``;
* ``gap_estimated`` ``g_e``: :class:`~baselines.kalman.SteadyStateKalman` on
  current and flux (``G_o + x_hat[2]``);
* ``gap_calculated`` ``g_c``: the magnet law ``G_calc = G_o B_o I / (I_o B)``
  (docs/model.md §8.3). For ``B <= b_min`` (default 0.05 T, i.e. a flux reading
  that no suspended magnet can have) or a non-finite reading it is set to
  ``gap_clip`` (0.1 m), so that the residuals become large but stay finite;
  every gap signal is clipped to ``[-gap_clip, gap_clip]``, so no NaN or inf
  leaks into the controller.

**Residuals.** ``r_me = g_m - g_e``, ``r_mc = g_m - g_c``, ``r_ec = g_e - g_c``
[m] and the coil-circuit residual [V]::

    r_u = u_f - R (I_f,k + I_f,k-1)/2 - (L (I_f,k - I_f,k-1) + N A (B_f,k - B_f,k-1))/dt

(the circuit law ``u = R I + L dI/dt + N A dB/dt`` of docs/model.md §3 over one
control period, with the measured current and flux and the voltage the
controller applied, which it knows exactly). ``u_f``, ``I_f``, ``B_f`` are the
voltage, current and flux through one and the same first-order low-pass (gain
0.2 per sample, about 5 ms; running means over the first samples): the law is
linear, so it holds for the filtered signals, while a raw reading's difference
over one period carries its sensor noise times ``N A / dt`` (0.01 T -> 200 V per
sample), whose latest sample the ``tau_u`` smoothing cannot average; that noise
set the circuit threshold (about 1 V RMS on ``s_u``, ``h_u`` 7.5-9.9 V) and now
stays far below it (``h_u`` 3.8 V). ``R`` is the online
estimate ``R_hat`` (signal ``R_estimate``): the plant's coil resistance
drifts as the coil warms (``R_factor``), and an ``R`` error of ``dR`` biases
every circuit residual by ``dR I``, which false alarms took for a flux or
current fault. Over the first ``r_learn`` = 0.4 s it is the mean of
``u_f - L dI_f/dt - N A dB_f/dt`` over the mean current (a ratio of means, so the
derivative terms telescope to an end-point difference of the low-passed
readings; the first 25 samples are skipped), with the circuit tests off and
their filters at zero; then it is held (``r_tau > 0`` keeps tracking it slowly,
frozen once an alarm is raised or a test is high). About +-0.05 ohm of
estimation error remains.

**Operating point.** Over the same window the means of the current and flux
readings give the operating point ``(I_eq, B_eq)`` (a payload moves it: +20 %
raises both by about ``sqrt(1.2)``), then held. The Kalman filter is linearised
around it: deviations ``I - I_eq``, ``B - B_eq``, input ``u - R_hat I_eq``, and
``g_e = G_eq + x_hat[2]`` with ``G_eq = G_o B_o I_eq / (I_o B_eq)`` (the magnet
law at that point). Linearised at ``(I_o, B_o)`` the estimate kept a standing
offset of about 0.9 mm at +20 % payload after the gradient, and ``r_me`` came
within 2 % of its threshold. The thresholds are calibrated over the drifted
plant (``R_factor`` 0.9-1.4, payload -20..+20 kg).
Each residual is smoothed by a
first-order filter (exponentially weighted mean) ``s += a (r - s)`` with
``a = 1 - exp(-dt/T)``: ``T = tau_gap`` (5 ms) for the three gap residuals,
``T = tau_u`` for ``r_u``.

**Tests and persistence.** A test fires when ``|s| > h`` for ``persistence``
consecutive samples (``persistence_u`` for the circuit test). Smoothing plus
run length reject a single-sample outlier of size ``A`` as long as it keeps
``|s|`` above ``h`` for fewer than ``persistence`` samples, i.e.
``A < h exp(persistence dt/T) / a`` (about 15 ``h``, 10 mm on ``r_mc``, with
the defaults); a larger one-sample jump raises an alarm (and, while not
confirmed, is excluded from the vote by the suspect rule below).
The thresholds ``h`` come from fault-free
closed-loop runs (:mod:`baselines.calibrate_fdi`, stored in
``baselines/data/fdi_thresholds.json``): threshold = safety factor x the
largest ``|s|`` seen over all calibration episode-steps; the false-alarm
figure achieved on separate seeds is stored beside them.

**Residual signatures** (why each sensor is or is not isolable). In steady
state, with ``k_G = dG_calc/dI = G_o/I_o`` = 1.5 mm/A:

=============  =========  =========  ==============================  =================
fault on       ``r_me``   ``r_mc``   ``r_ec``                        ``r_u``
=============  =========  =========  ==============================  =================
gap            fires      fires      0 (neither uses the gap sensor) 0
current        fires      fires      ~0 (Kalman 1.503 mm/A ~ calc)   ``-R dI`` persists
flux           fires      fires      grows (Kalman -24.5 vs calc     transient only
                                     -15 mm/T; time constant ~1 s)   (``-N A dB/dt``)
=============  =========  =========  ==============================  =================

So with the three gap signals alone, a **current** fault has the signature of
a gap fault (the steady Kalman filter's gap sensitivity to a current offset
equals the magnet law's to 0.2 %): est and calc move together and the gap
sensor looks like the odd one out. The coil-circuit residual ``r_u`` breaks
the tie: it does not use the gap sensor and only a current fault leaves it
biased (``-R dI``, 10 V per A against about 1 V of noise). A **flux** fault
changes est and calc differently (the Kalman filter also uses the force
balance ``M zddot ~ K_b b``, which a flux offset violates), so ``r_ec``
grows, but slowly; a step in the flux reading also kicks ``r_u`` (by
``N A dB / T``), which decays with ``tau_u``.

Two more circuit residuals, of the same form, tell flux from current once
``r_u`` fires: ``r_ub`` uses the *virtual flux* ``B_o (I/I_o)(G_o/g_m)``
instead of the flux reading (flux-free) and ``r_ui`` the *virtual current*
``I_o (B/B_o)(g_m/G_o)`` instead of the current reading (current-free); both
are smoothed like ``r_u``. Under a flux fault ``r_ub`` stays quiet and
``r_ui`` fires; under a current fault the reverse.

**Isolation rule** (evaluated every step; the result is latched until the
env's ``episode_start``):

0. an *invalid reading*, i.e. one that is not finite or not strictly inside
   its sensor's range (``sensors``, a :class:`~maglev_gym.sensors.SensorSpec`;
   the env clips to the range, so a saturated reading sits on an end), is a
   fault of that sensor: it is added to the isolated set at that sample, the
   Kalman filter skips that channel's correction, and the signals derived
   from the reading hold their last value and do not vote;
1. circuit test confirmed (nothing or only the gap isolated) -> flux sensor
   (1) if ``|s_ub| < |s_ui|``, else current sensor (2); but if neither
   ``|s_ub|`` nor ``|s_ui|`` has stayed below ``h_u / 2`` for the last
   ``persistence_u`` samples (no pair of sensors agrees:
   more than one fault, which the residuals cannot tell apart) nothing is
   re-isolated and the **fail-safe** flag is raised instead;
2. otherwise ``r_me`` or ``r_mc`` test confirmed -> gap sensor (0);
3. ``r_ec`` test confirmed alone -> alarm without isolation.

4. one of flux or current isolated and the pair left disagrees (``s_ui``
   for gap and flux, ``s_ub`` for gap and current, confirmed like the
   circuit test) -> a second fault with no redundancy left: fail-safe.

**Several sensors.** The isolated sensors are a set (state column
``isolated_mask``, bit k = ``SENSORS[k]``; :meth:`FaultTolerantGap.isolated_mask`,
and ``Diagnosis.isolated_mask`` where the interface has the field); ``isolated``
stays the first isolated sensor. Two isolated sensors, or an ambiguous
second fault (rules 1 and 4), raise the latched ``failsafe`` flag (signal
``failsafe``, and the alarm): the analytic redundancy is exhausted, the
diagnosis is not refined further and the loop runs on what is left (below).

Because the circuit test (time constant ``tau_u``, persistence 20) confirms
later than the gap tests, a gap isolation (0) may later be *re-isolated* as
flux or current (never back to healthy, never between flux and current).
``isolate_flux_current=False`` disables rule 1 (every detection then isolates
the gap sensor, the source's scheme).

**Isolable steps** (catalogue magnitudes, checked in ``tests/test_fdi.py``): a
flux bias of 0.1 T kicks ``r_u`` by ``N A dB`` (10 V on ``s_u``, spread over a few
samples by the low-pass), far above ``h_u`` = 3.8 V, and the flux-free residual
stays quiet: isolated as the flux sensor; a current bias of 1 A (``-R dI`` = 10 V)
is isolated as the current sensor.

**Not isolable.** A
slow flux *drift* (0.1 T/s) leaves ``r_u`` at ``N A dB/dt`` ~ 2 V, below the
threshold, while the gap tests fire: it is isolated as a gap fault and the
suspension is lost (as without FTC). Extra white *noise* on the flux reading
is isolated as a gap fault (``r_u`` averages it out); the loop survives.
Extra white noise on the current (0.5 A, scenario ``noise-current``, track
``both``) is detected only now and then and then *misisolated as a gap
fault*: it reaches the calculated gap as ``k_G x 0.5 A`` = 0.75 mm per
sample, about 0.24 mm RMS after the 5 ms smoothing against ``h_mc`` = 0.69 mm,
so the ``r_mc`` test is confirmed on the odd run of large samples, while
``r_me`` (Kalman, about 0.4-0.7 ``h_me``) and the circuit test (``r_u``
averages the noise out, about 0.1 ``h_u``) stay quiet. Measured with the
paper gains, seeds 0-19: an alarm in 8 of 20 episodes (delay after the 1 s
onset 0.2-3.2 s, mean 1.7 s), each isolating the gap sensor (isolation
correct in 0 of 20); the other 12 pass without alarm. The loop survives in
all 20 either way (after the wrong isolation it runs on the mean of est and
calc, which both carry the current noise), with gap figures as without FTC.

**Voting and reconfiguration** (``gap_used``, the gap fed to the outer loop,
and ``flux_used``, the flux fed to the inner loop):

* healthy (nothing isolated): mean of the three (spec eq. 12); while the
  circuit test is above its threshold (not yet confirmed: current or flux
  suspect) the measured gap alone; while a gap
  test is above its threshold but not yet confirmed (a *suspect* gap
  reading, ``suspect_exclusion=True``, default) the mean of est and calc is
  used for that step instead, so that the few samples of persistence do not
  feed a failed reading to the controller; a one-sample outlier then only
  costs one step of eq. 13, and no alarm;
* gap sensor isolated: mean of est and calc (spec eq. 13), or the measured
  gap while the circuit test is above its threshold (a current or flux fault
  that the gap tests caught first);
* current sensor isolated: est and calc both use the current, so the
  measured gap alone; the inner loop keeps the measured flux;
* flux sensor isolated: the measured gap alone, and the inner loop is fed the
  *virtual flux* ``B_o (I/I_o) (G_o/g_m)`` from current and measured gap
  (the magnet law again) in place of the failed flux reading;
* fail-safe (redundancy exhausted): nothing isolated -> the measured gap and
  flux, i.e. the loop without FDI; gap isolated -> est and calc (never the
  measured gap again); current isolated -> the Kalman estimate (also while
  ``s_ui`` is above ``h_u``); flux isolated -> the Kalman estimate with the
  virtual flux from it; gap and current -> the Kalman estimate; gap and
  flux -> the Kalman estimate and the virtual flux from it; flux and current
  -> the measured gap with the last flux fed; all three -> the last values
  fed. In the gap-isolated mode the measured gap is used while the circuit
  test is high only if ``s_ub`` or ``s_ui`` is below ``h_u`` (the gap agrees
  with current or flux).

``diagnosis(state)`` returns ``alarm`` (a test has been confirmed since the
last reset; latched), ``isolated`` (the first isolated sensor: 0 gap, 1 flux,
2 current, -1 none) and, where the interface has the field, ``isolated_mask``.

**Modules** (the package re-exports the names of its ``__all__``):
:mod:`baselines.fdi.thresholds` (:class:`FDIThresholds`, the calibrated file,
:func:`calculated_gap`), :mod:`baselines.fdi.kernel` (the compiled step and its
named layouts :data:`STATE_FIELDS`, :data:`~baselines.fdi.kernel.COEF_FIELDS`),
:mod:`baselines.fdi.ftc` (:class:`FaultTolerantGap`, :class:`FTCController`,
:func:`ftc_controller`, :func:`paper_ftc`), :mod:`baselines.fdi.oracle`
(the reference bounds ``oracle-ftc`` / ``oracle-i-ftc``: the FTC with ground-truth
isolation, :class:`~baselines.fdi.oracle.OracleFTC`), :mod:`baselines.fdi.cusum`
(``cusum-ftc``: the same FTC isolated by Page's CUSUM tests on these residuals,
:class:`~baselines.fdi.cusum.CusumFTC`), :mod:`baselines.fdi.robustness`
(the robustness cases and ``python -m baselines.fdi.robustness``).
"""

from baselines.fdi.ftc import FaultTolerantGap, FTCController, ftc_controller, paper_ftc
from baselines.fdi.kernel import SENSORS, STATE_FIELDS
from baselines.fdi.thresholds import THRESHOLDS_PATH, FDIError, FDIThresholds, calculated_gap

__all__ = [
    "FDIError",
    "FDIThresholds",
    "THRESHOLDS_PATH",
    "SENSORS",
    "STATE_FIELDS",
    "calculated_gap",
    "FaultTolerantGap",
    "FTCController",
    "ftc_controller",
    "paper_ftc",
]
