"""The published baseline's report tables: ``python -m baselines.report``.

Usage::

    python -m baselines.report [--seeds N] [--out results/report.md] \\
        [--json results/report.json] [--vector]

Every number of the tables is computed here from the project's own functions
(:func:`baselines.analysis.analyse`, :func:`baselines.evaluate.evaluate`,
:mod:`maglev_gym.evaluation.metrics`); none is typed by hand, except the source's
published figures (:data:`SOURCE_FIGURES`). The Markdown goes to stdout (and
to ``--out``), the data and the run's configuration to ``--json`` (both
written atomically: temporary file, then ``os.replace``); progress goes to
stderr.

**Sections.**

1. *Reproduction of the published controller* (:data:`~baselines.controllers.PAPER_GAINS`):
   one row per requirement of docs/model.md §7 and per figure the source reports.
   Columns: the limit, the source's figure, the linear analysis (discrete,
   ZOH at the env's control period), the nonlinear env's time history (mean
   over seeds ``0 .. N-1``; stochastic figures from ``nominal-rough``,
   deterministic ones from ``nominal-gradient``) with the env's default sensor
   noise, and the same with every sensor's noise set to 0
   (:data:`baselines.evaluate.NOISELESS`), and met/missed. Each requirement is
   judged (:func:`baselines.analysis.check_requirements`, bounds of
   :class:`~baselines.analysis.Requirements` unchanged) on the figure it is
   defined on: margins and bandwidths on the linear analysis, the stochastic
   and deterministic time-response requirements on the nonlinear env as it
   runs by default (sensor noise on). ``u_noise_rms`` on the nonlinear env is
   the RMS of ``u - u_o`` after the transient in a run with **no track input**
   (track mode ``none``) and default sensor noise, so that all the voltage
   variation is caused by sensor noise (:data:`NO_TRACK`).
2. *Linear vs nonlinear stochastic RMS*: ``zddot_rms``, ``i_rms``, ``gap_rms``
   for three inputs: rail roughness only (linear: discrete Lyapunov of
   :func:`~baselines.analysis.analyse`, which has **no** sensor noise;
   nonlinear: ``nominal-rough`` with noiseless sensors), sensor noise only
   (linear: discrete Lyapunov driven by the gap and flux noise,
   :func:`linear_sensor_noise_rms`; nonlinear: the no-track run) and both
   (linear: root sum of squares, the two inputs being independent;
   nonlinear: ``nominal-rough`` as the env runs). Nonlinear figures are means
   over seeds of the per-episode RMS with their standard error
   (``std(ddof=1) / sqrt(n)``).
3. *Fault tolerance*: ``paper`` vs ``paper-ftc`` on the source's fault
   (``paper-gap-failure-gradient`` / ``-rough``): survived fraction, detection
   delay, isolation correct, and the largest ``|G - G_fault-free|`` at
   ``t >= onset``, where ``G_fault-free`` is the same controller's true gap on
   the fault-free scenario with the same track (``nominal-gradient`` /
   ``nominal-rough``) and the same seed (the rail and sensor-noise streams are
   identical up to the onset; for a lost suspension the comparison stops at
   the termination). False alarms: ``paper-ftc`` on fault-free seeds
   ``FA_SEED_OFFSET + 0 .. M-1`` (fresh: the FDI thresholds were calibrated on
   seeds 0-127 and validated on 100000-100127, :mod:`baselines.calibrate_fdi`)
   of ``nominal-rough``, ``nominal-gradient`` and the fault-free rough +
   gradient track of the single-fault scenarios (:data:`NOMINAL_BOTH`).
4. *Whole catalogue*: means over seeds of :mod:`maglev_gym.evaluation.metrics` for
   ``paper`` and ``paper-ftc`` on every catalogue scenario (or
   ``--scenarios``), through :func:`baselines.evaluate.evaluate`.
5. *predict() cost*: microseconds per ``policy.predict(obs)`` call for one
   env (``obs`` of shape ``(1, n_sensors)``, state passed back as in
   :mod:`maglev_gym.evaluation.rollout`), median over repeats.

**JSON.** ``{"config": {...}, "linear": {...}, "reproduction": [...],
"stochastic_agreement": [...], "fault_tolerance": [...], "false_alarms":
{...}, "catalogue": [...], "predict_cost": [...], "markdown": str}``.
``config`` holds the seeds, the command line, the date (UTC), the git commit,
the platform and the versions of Python, numpy, scipy, gymnasium, numba,
python-control and maglev-gym, and the wall time. ``catalogue`` holds
:mod:`baselines.evaluate`'s result objects (with per-seed metrics). All SI;
non-finite numbers are ``null``.

**Modules** (one job each): :mod:`~baselines.report.runner` (the constants,
the cached :class:`Runner`, :func:`mean_se`, :func:`rel_diff`),
:mod:`~baselines.report.markdown` (number and table formatting), one module per
section (:mod:`~baselines.report.reproduction`,
:mod:`~baselines.report.agreement`, :mod:`~baselines.report.fault_tolerance`,
:mod:`~baselines.report.false_alarms`, :mod:`~baselines.report.catalogue`,
:mod:`~baselines.report.predict`), :mod:`~baselines.report.build`
(:func:`build_report`) and :mod:`~baselines.report.cli` (:func:`main`, run by
``python -m baselines.report``).
"""

from baselines.report.agreement import linear_sensor_noise_rms
from baselines.report.build import build_report
from baselines.report.cli import main
from baselines.report.fault_tolerance import FAILURE_SCENARIOS, max_deviation_after_onset
from baselines.report.predict import predict_cost
from baselines.report.reproduction import SOURCE_FIGURES
from baselines.report.runner import (
    CONTROLLERS,
    DEFAULT_FA_SEEDS,
    DEFAULT_SEEDS,
    FA_SEED_OFFSET,
    NO_TRACK,
    NOMINAL_BOTH,
    ReportError,
    Runner,
    mean_se,
    rel_diff,
)
from baselines.report.runner import DETERMINISTIC_KEYS as DETERMINISTIC_KEYS
from baselines.report.runner import DT as DT
from baselines.report.runner import STOCHASTIC_KEYS as STOCHASTIC_KEYS

__all__ = [
    "ReportError",
    "CONTROLLERS",
    "DEFAULT_SEEDS",
    "DEFAULT_FA_SEEDS",
    "FA_SEED_OFFSET",
    "SOURCE_FIGURES",
    "FAILURE_SCENARIOS",
    "NO_TRACK",
    "NOMINAL_BOTH",
    "Runner",
    "linear_sensor_noise_rms",
    "mean_se",
    "rel_diff",
    "max_deviation_after_onset",
    "predict_cost",
    "build_report",
    "main",
]
