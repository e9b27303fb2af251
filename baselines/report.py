"""The README's result tables for the published baseline: ``python -m baselines.report``.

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
   one row per requirement of spec section 6 and per figure the source reports.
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
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from baselines.analysis import (
    Requirements,
    analyse,
    check_requirements,
    closed_loop,
    lyap_batch,
)
from baselines.controllers import PAPER_GAINS, ClassicalGains
from maglev_gym.evaluation.evaluate import NOISELESS, evaluate
from maglev_gym.evaluation.metrics import TRANSIENT, aggregate, settling_time, window_rms
from maglev_gym.evaluation.registry import make_policy
from maglev_gym.evaluation.rollout import EpisodeRecord
from maglev_gym.io import atomic_write_text, write_json
from maglev_gym.params import EMSParams
from maglev_gym.scenarios import (
    EPISODE_DURATION,
    Scenario,
    ScenarioError,
    get_scenario,
    list_scenarios,
)
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec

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

CONTROLLERS: tuple[str, ...] = ("paper", "paper-ftc")
"""The published baseline: the source's classical controller, without and with FTC."""

DEFAULT_SEEDS = 20
"""Default number of seeds (``0 .. N-1``) per scenario and controller."""

DEFAULT_FA_SEEDS = 50
"""Default number of fault-free seeds per track for the false-alarm count."""

FA_SEED_OFFSET = 200_000
"""First false-alarm seed (outside the FDI's calibration and validation seeds)."""

DT = 1e-3
"""Control period [s] of the env (``MaglevEMS-v0`` default) and of the linear analysis."""

SOURCE_FIGURES: dict[str, tuple[float, str]] = {
    "zddot_rms": (0.26, "0.26"),
    "i_rms": (1.0, "~1"),
    "u_noise_rms": (25.0, "~25"),
}
"""The source's published figures for its selected controller (spec section 7)."""

FAILURE_SCENARIOS: dict[str, str] = {
    "paper-gap-failure-gradient": "nominal-gradient",
    "paper-gap-failure-rough": "nominal-rough",
}
"""Source's fault scenario -> its fault-free counterpart (same track)."""

NO_TRACK = Scenario(
    "report-no-track", 1, "Fault-free, no track input (track mode none): every voltage "
    "variation is caused by sensor noise.", {"mode": "none"}, (), duration=EPISODE_DURATION)
"""Scenario of the nonlinear ``u_noise_rms`` and of the sensor-noise-only RMS."""

NOMINAL_BOTH = Scenario(
    "report-nominal-both", 1, "Fault-free; gradient + rough track (the track of the "
    "single-fault catalogue scenarios).", {"mode": "both"}, (), duration=EPISODE_DURATION)
"""Fault-free rough + gradient track, for the false-alarm count."""

STOCHASTIC_KEYS: tuple[str, ...] = ("zddot_rms", "i_rms", "gap_rms")
DETERMINISTIC_KEYS: tuple[str, ...] = ("gap_peak", "u_peak", "settling_time")

_UNITS = {"zddot_rms": "m/s^2", "i_rms": "A", "gap_rms": "mm", "gap_peak": "mm",
          "u_peak": "V", "settling_time": "s", "u_noise_rms": "V", "pm": "deg",
          "inner_crossover_hz": "Hz", "outer_crossover_hz": "Hz"}
_SCALE = {"gap_rms": 1e3, "gap_peak": 1e3}


class ReportError(ValueError):
    """Bad argument to the report generator."""


# ----------------------------------------------------------------- helpers
def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean and standard error ``std(ddof=1) / sqrt(n)`` of the finite values.

    Returns:
        ``(mean, se)``; ``se`` is NaN for fewer than two values, both NaN for none.
    """
    a = np.asarray([v for v in values if v is not None], dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan, math.nan
    se = float(a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1 else math.nan
    return float(a.mean()), se


def rel_diff(value: float, reference: float) -> float:
    """``(value - reference) / reference`` (NaN when the reference is 0 or not finite)."""
    if not (math.isfinite(reference) and reference != 0 and math.isfinite(value)):
        return math.nan
    return (value - reference) / reference


def linear_sensor_noise_rms(gains: ClassicalGains = PAPER_GAINS,
                            params: EMSParams | None = None, dt: float = DT,
                            sensors: SensorSpec | None = None) -> dict[str, float]:
    """Stationary RMS caused by white gap and flux sensor noise alone (discrete, linear).

    The closed loop of :func:`baselines.analysis.closed_loop` driven by the
    noise ``[n_gap, n_flux]`` of per-sample std ``sensors.gap_noise``,
    ``sensors.flux_noise``: ``X = A X A' + B_n S B_n'``. The current sensor is
    not used by the classical controller.

    Returns:
        ``zddot_rms`` [m/s^2], ``i_rms`` [A], ``gap_rms`` [m] (true gap) and
        ``u_noise_rms`` [V] (equals :func:`baselines.analysis.noise_rms_batch`).
    """
    s = sensors or SensorSpec()
    cl = closed_loop(gains, params, dt, "discrete")
    S = np.diag([s.gap_noise**2, s.flux_noise**2])
    Q = np.einsum("pia,ab,pjb->pij", cl.B_n, S, cl.B_n)
    X = lyap_batch(cl.A, Q, True)[0]
    var_u = cl.C_u[0] @ X @ cl.C_u[0] + cl.D_n[0] @ S @ cl.D_n[0]
    return {"zddot_rms": float(math.sqrt(cl.c_acc @ X @ cl.c_acc)),
            "i_rms": float(math.sqrt(X[0, 0])), "gap_rms": float(math.sqrt(X[2, 2])),
            "u_noise_rms": float(math.sqrt(var_u))}


def max_deviation_after_onset(faulty: EpisodeRecord, fault_free: EpisodeRecord) -> float:
    """Largest ``|G_faulty - G_fault-free|`` [m] over the common samples at ``t >= onset``.

    Raises:
        ReportError: the records have different time grids.
    """
    n = min(faulty.t.size, fault_free.t.size)
    if not np.allclose(faulty.t[:n], fault_free.t[:n]):
        raise ReportError("records have different time grids")
    mask = faulty.t[:n] >= faulty.fault_onset
    if not mask.any():
        return math.nan
    return float(np.max(np.abs(faulty.gap[:n][mask] - fault_free.gap[:n][mask])))


def _no_track_u_rms(rec: EpisodeRecord, transient: float) -> float:
    return window_rms(rec.t, rec.voltage - rec.u_o, transient)


# ------------------------------------------------------------------ runner
@dataclass
class Runner:
    """Runs (controller, scenario, seeds, env_kwargs) once through :func:`evaluate`; cached.

    Attributes:
        vector: Use the native vector env.
        transient: RMS transient [s].
        dt: Control period [s] the policies are built for.
        log: Progress sink (stderr by default).
    """

    vector: bool = False
    transient: float = TRANSIENT
    dt: float = DT
    log: Callable[[str], None] = _log
    _policies: dict[str, Any] = field(default_factory=dict)
    _cache: dict[tuple, tuple[dict[str, Any], dict[int, EpisodeRecord] | None]] = field(
        default_factory=dict)
    n_runs: int = 0

    def policy(self, name: str) -> Any:
        """The (cached) policy of a registered name."""
        if name not in self._policies:
            self._policies[name] = make_policy(name, dt=self.dt)
        return self._policies[name]

    def run(self, controller: str, scenario: str | Scenario, seeds: Sequence[int],
            env_kwargs: dict[str, Any] | None = None, keep: bool = False
            ) -> tuple[dict[str, Any], dict[int, EpisodeRecord]]:
        """Result object (:mod:`baselines.evaluate` schema) and, with ``keep``, the records.

        The result's ``scenario`` is the scenario's name.
        """
        name = scenario.name if isinstance(scenario, Scenario) else scenario
        kw_key = repr(sorted((env_kwargs or {}).items()))
        key = (controller, name, tuple(seeds), kw_key)
        hit = self._cache.get(key)
        if hit is not None and (not keep or hit[1] is not None):
            return hit[0], hit[1] or {}
        t0 = time.perf_counter()
        res, recs = evaluate(self.policy(controller), scenario, list(seeds), label=controller,
                             spec=controller, vector=self.vector, transient=self.transient,
                             keep=list(seeds) if keep else (), env_kwargs=env_kwargs)
        res["scenario"] = name
        self._cache[key] = (res, recs if keep else None)
        self.n_runs += 1
        noise = " (noiseless sensors)" if env_kwargs == NOISELESS else ""
        self.log(f"  {name}{noise} / {controller}: {len(seeds)} seeds in "
                 f"{time.perf_counter() - t0:.1f} s")
        return res, recs


# --------------------------------------------------------------- formatting
def _num(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    x = float(x)
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf"
    if x == 0:
        return "0"
    return f"{x:.{digits}g}" if abs(x) < 10 ** digits else f"{x:.0f}"


def _pm(mean: float, se: float, digits: int = 3) -> str:
    if not math.isfinite(se):
        return _num(mean, digits)
    return f"{_num(mean, digits)} ± {_num(se, 2)}"


def _pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:+.1f} %"


def _table(head: Sequence[str], rows: Sequence[Sequence[str]], align: str = "") -> str:
    align = align or "l" + "r" * (len(head) - 1)
    sep = ["---:" if a == "r" else ":---:" if a == "c" else "---" for a in align]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join(sep) + " |"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _limit_text(limit: Any, scale: float = 1.0) -> str:
    if isinstance(limit, tuple):
        return f"{_num(limit[0] * scale)} - {_num(limit[1] * scale)}"
    return f"< {_num(limit * scale)}"


# ---------------------------------------------------------------- section 1
_REQ_ROWS: tuple[tuple[str, str, str, str], ...] = (
    # (requirement name of check_requirements, figure key, label, basis)
    ("zddot_rms", "zddot_rms", "RMS vertical acceleration (ride quality)", "nonlinear"),
    ("gap_rms", "gap_rms", "RMS air-gap variation", "nonlinear"),
    ("gap_peak", "gap_peak", "peak air-gap deviation", "nonlinear"),
    ("u_peak", "u_peak", "peak control effort u_p = max abs(u - u_o)", "nonlinear"),
    ("settling_time", "settling_time", "settling time", "nonlinear"),
    ("phase_margin", "pm", "outer (gap) loop phase margin", "linear"),
    ("inner_bandwidth", "inner_crossover_hz", "inner (flux) loop bandwidth (crossover)",
     "linear"),
    ("outer_bandwidth", "outer_crossover_hz", "outer (gap) loop bandwidth (crossover)",
     "linear"),
)


def _reproduction(runner: Runner, seeds: list[int], linear: dict[str, Any],
                  requirements: Requirements) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Rows of table 1 and the figures they were judged on."""
    rough, _ = runner.run("paper", "nominal-rough", seeds, keep=True)  # kept for table 3
    rough_q, _ = runner.run("paper", "nominal-rough", seeds, NOISELESS)
    grad, _ = runner.run("paper", "nominal-gradient", seeds, keep=True)
    grad_q, grad_q_recs = runner.run("paper", "nominal-gradient", seeds, NOISELESS, keep=True)
    quiet, quiet_recs = runner.run("paper", NO_TRACK, seeds, keep=True)
    nl = {k: rough["metrics"][k] for k in STOCHASTIC_KEYS}
    nl.update({k: grad["metrics"][k] for k in DETERMINISTIC_KEYS})
    nl_q = {k: rough_q["metrics"][k] for k in STOCHASTIC_KEYS}
    nl_q.update({k: grad_q["metrics"][k] for k in DETERMINISTIC_KEYS})
    # the linear analysis' settling rule has no floor: the noiseless figure without it
    settle0 = [settling_time(r.t, r.gap_deviation, r.gradient_start, settle_floor=0.0)
               for r in grad_q_recs.values()]
    nl_q["settling_time_no_floor"] = aggregate([{"s": v} for v in settle0])["s"]
    u_noise = [_no_track_u_rms(r, runner.transient) for r in quiet_recs.values()]
    nl["u_noise_rms"], u_noise_se = mean_se(u_noise)
    judged = {k: linear[k] for k in ("pm", "inner_crossover_hz", "outer_crossover_hz",
                                     "inner_bw3db_hz", "outer_bw3db_hz")}
    judged.update({k: nl[k] for k in STOCHASTIC_KEYS + DETERMINISTIC_KEYS})
    verdict = check_requirements(judged, requirements)
    verdict_lin = check_requirements(linear, requirements)
    verdict_q = check_requirements({**judged, **{k: nl_q[k] for k in STOCHASTIC_KEYS
                                                 + DETERMINISTIC_KEYS}}, requirements)
    rows: list[dict[str, Any]] = []
    for req, key, label, basis in _REQ_ROWS:
        value, limit, met = verdict[req]
        src = SOURCE_FIGURES.get(key)
        rows.append({
            "requirement": req, "key": key, "quantity": label, "unit": _UNITS[key],
            "limit": limit, "source": src[0] if src else None,
            "source_text": src[1] if src else "-",
            "linear": linear[key], "nonlinear": nl.get(key), "nonlinear_noiseless": nl_q.get(key),
            "basis": basis, "value_judged": value, "met": bool(met),
            "met_linear": bool(verdict_lin[req][2]), "met_noiseless": bool(verdict_q[req][2]),
        })
    for key, label in (("i_rms", "RMS coil current deviation (stochastic)"),
                       ("u_noise_rms", "RMS control voltage from sensor noise (u_noise_rms)")):
        src = SOURCE_FIGURES[key]
        rows.append({
            "requirement": None, "key": key, "quantity": label, "unit": _UNITS[key],
            "limit": None, "source": src[0], "source_text": src[1], "linear": linear[key],
            "nonlinear": nl[key], "nonlinear_noiseless": nl_q.get(key) if key == "i_rms"
            else None, "basis": None, "value_judged": None, "met": None,
            "met_linear": None, "met_noiseless": None,
        })
    extra = {"nonlinear": nl, "nonlinear_noiseless": nl_q, "u_noise_rms_se": u_noise_se,
             "u_noise_rms_per_seed": u_noise, "judged_figures": judged,
             "verdict": verdict, "verdict_linear": verdict_lin, "verdict_noiseless": verdict_q}
    return rows, extra


def _format_reproduction(rows: list[dict[str, Any]], extra: dict[str, Any],
                         linear: dict[str, Any], linear_cont: dict[str, Any],
                         n_seeds: int, half_q: dict[str, float]) -> str:
    head = ["quantity", "unit", "limit", "source", "ours: linear (discrete, 1 ms)",
            "ours: nonlinear, sensor noise on (env default)", "ours: nonlinear, noiseless sensors",
            "judged on", "met"]
    body = []
    for r in rows:
        sc = _SCALE.get(r["key"], 1.0)
        lim = "-" if r["limit"] is None else _limit_text(r["limit"], sc)
        nl = _num(None if r["nonlinear"] is None else r["nonlinear"] * sc)
        nlq = _num(None if r["nonlinear_noiseless"] is None else r["nonlinear_noiseless"] * sc)
        if r["key"] == "settling_time":
            nlq += f" ({_num(extra['nonlinear_noiseless']['settling_time_no_floor'])} " \
                   "without the 1 mm floor)"
        if r["key"] == "u_noise_rms":
            nl += " (no track)"
            nlq = "0 by definition"
        if r["basis"] is None:
            judged, met = "-", "(objective)"
        else:
            judged = ("linear" if r["basis"] == "linear" else "nonlinear, sensor noise on")
            met = "met" if r["met"] else "**missed**"
            if r["basis"] == "nonlinear" and r["met_noiseless"] != r["met"]:
                met += f" (noiseless: {'met' if r['met_noiseless'] else 'missed'})"
        body.append([r["quantity"], r["unit"], lim, r["source_text"],
                     _num(r["linear"] * sc), nl if r["basis"] != "linear" else "-",
                     nlq if r["basis"] != "linear" else "-", judged, met])
    verdict = extra["verdict"]
    n_met = sum(bool(v[2]) for v in verdict.values())
    missed = [k for k, v in verdict.items() if not v[2]]
    n_lin = sum(bool(v[2]) for v in extra["verdict_linear"].values())
    body.append(["all Table I limits met", "-", "-", "yes", f"{n_lin}/{len(verdict)}", "-", "-",
                 "as above", f"{n_met}/{len(verdict)}"
                 + (f": **missed {', '.join(missed)}**" if missed else ": all met")])
    lines = [
        "### 1. Reproduction of the published controller",
        "",
        f"Published controller (spec section 7) at the env's control period of {DT * 1e3:g} ms. "
        f"Nonlinear columns: means over seeds 0..{n_seeds - 1} of the `MaglevEMS-v0` time "
        "history (RMS after the "
        f"{TRANSIENT:g} s start-up transient); stochastic figures from `nominal-rough`, "
        "peak/settling figures from `nominal-gradient`. 'Sensor noise on' is the env as it "
        "runs (default sensor noise); 'noiseless sensors' sets every sensor's noise std to 0. "
        "Margins and bandwidths are judged on the linear analysis, the time-response "
        "requirements on the nonlinear env with sensor noise on; bounds as in spec section 6 "
        "(`Requirements()` defaults, bandwidth = loop crossover frequency).",
        "",
        _table(head, body, "llllrrrll"),
        "",
        "Notes (generated):",
        "",
        f"- `u_noise_rms`, nonlinear: RMS of `u - u_o` after {TRANSIENT:g} s in a run with no "
        "track input (track mode `none`) and default sensor noise, so every voltage "
        f"variation is caused by sensor noise (± standard error "
        f"{_num(extra['u_noise_rms_se'], 2)} V over {n_seeds} seeds); linear: discrete "
        "Lyapunov equation driven by white gap and flux noise of the env's per-sample std.",
        f"- Inner loop measured as the closed-loop -3 dB bandwidth instead of the crossover: "
        f"{_num(linear['inner_bw3db_hz'])} Hz, also below the 50-100 Hz band; the bound is "
        "kept as specified and reported missed.",
        f"- Continuous-time linear analysis of the same design: zddot_rms "
        f"{_num(linear_cont['zddot_rms'])} m/s^2, i_rms {_num(linear_cont['i_rms'])} A, "
        f"u_noise_rms {_num(linear_cont['u_noise_rms'])} V, PM {_num(linear_cont['pm'])} deg, "
        f"inner crossover {_num(linear_cont['inner_crossover_hz'])} Hz: sampling at 1 ms does "
        "not explain the gap to the source's figures.",
        f"- Ride quality: ours {_num(linear['zddot_rms'])} m/s^2 (linear) against the source's "
        f"{SOURCE_FIGURES['zddot_rms'][1]}. RMS scales with the square root of the roughness "
        "intensity; with half our intensity (`q = pi^2 A_r V_v`, e.g. a single- vs "
        "double-sided PSD factor of 2) the linear figures would be zddot_rms "
        f"{_num(half_q['zddot_rms'])} m/s^2 and i_rms {_num(half_q['i_rms'])} A. This is a "
        "hypothesis about the source's convention; our default (spec section 5, "
        "`q = 2 pi^2 A_r V_v`) is kept.",
        "- Control noise: the source does not state its sensor noise levels; ours (env "
        "default: gap 0.15 mm, flux 0.01 T per sample) give the figure above, and it scales "
        "linearly with them.",
        "- Sensor noise inflates the nonlinear `u_peak` (sample-to-sample voltage jumps of "
        "the PI's direct feedthrough); the noiseless column is the deterministic response the "
        "linear analysis predicts.",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------- section 2
def _agreement(runner: Runner, seeds: list[int], linear: dict[str, Any],
               lin_noise: dict[str, float]) -> list[dict[str, Any]]:
    rough, _ = runner.run("paper", "nominal-rough", seeds)
    rough_q, _ = runner.run("paper", "nominal-rough", seeds, NOISELESS)
    quiet, _ = runner.run("paper", NO_TRACK, seeds, keep=True)
    rows = []
    for key in STOCHASTIC_KEYS:
        lin = {"rail roughness only": linear[key], "sensor noise only": lin_noise[key],
               "rail roughness + sensor noise": math.hypot(linear[key], lin_noise[key])}
        runs = {"rail roughness only": (rough_q, "nominal-rough, noiseless sensors"),
                "sensor noise only": (quiet, "no track (mode none), sensor noise on"),
                "rail roughness + sensor noise": (rough, "nominal-rough, sensor noise on")}
        for case, (res, what) in runs.items():
            vals = [r[key] for r in res["per_seed"]]
            m, se = mean_se(vals)
            pooled = math.sqrt(float(np.mean(np.square(vals))))
            d = rel_diff(m, lin[case])
            rows.append({"figure": key, "input": case, "nonlinear_run": what,
                         "linear": lin[case], "nonlinear_mean": m, "nonlinear_se": se,
                         "nonlinear_pooled": pooled, "rel_diff": d,
                         "diff_in_se": (m - lin[case]) / se if se > 0 else math.nan,
                         "n_seeds": len(vals)})
    return rows


def _format_agreement(rows: list[dict[str, Any]], linear_includes_noise: bool) -> str:
    head = ["figure", "unit", "input", "linear (discrete Lyapunov)",
            "nonlinear (mean ± s.e.)", "rel. diff", "diff / s.e."]
    body = []
    for r in rows:
        sc = _SCALE.get(r["figure"], 1.0)
        body.append([r["figure"], _UNITS[r["figure"]], r["input"], _num(r["linear"] * sc, 4),
                     _pm(r["nonlinear_mean"] * sc, r["nonlinear_se"] * sc, 4),
                     _pct(r["rel_diff"]), _num(r["diff_in_se"], 2)])
    by = {(r["figure"], r["input"]): r for r in rows}
    sentences = []
    for key in STOCHASTIC_KEYS:
        a = by[(key, "rail roughness only")]
        c = by[(key, "rail roughness + sensor noise")]
        n = by[(key, "sensor noise only")]
        z = a["diff_in_se"]
        if math.isfinite(z) and abs(z) <= 2:
            why = "within two standard errors, i.e. explained by sampling error alone"
        elif math.isfinite(z):
            why = (f"{abs(z):.1f} standard errors away, beyond the sampling error; "
                   "candidates: the nonlinear magnet (force ~ (I/G)^2, flux ~ I/G) and the "
                   "per-episode estimator (the mean of per-episode RMS is biased low by "
                   "Jensen's inequality; pooled RMS over all episodes "
                   f"{_num(a['nonlinear_pooled'] * _SCALE.get(key, 1.0), 4)})")
        else:
            why = "(standard error not available with one seed)"
        add = math.hypot(a["nonlinear_mean"], n["nonlinear_mean"])
        sentences.append(
            f"- `{key}`: rail only, nonlinear vs linear {_pct(a['rel_diff'])} ({why}). With "
            "sensor noise on the nonlinear figure changes by "
            f"{_pct(rel_diff(c['nonlinear_mean'], a['nonlinear_mean']))} (linear: "
            f"{_pct(rel_diff(c['linear'], a['linear']))}; different realisations, since "
            "the noise changes the loop); root-sum-square of the two separate nonlinear runs "
            f"{_num(add * _SCALE.get(key, 1.0), 4)} vs the combined run "
            f"{_num(c['nonlinear_mean'] * _SCALE.get(key, 1.0), 4)} (independent inputs add "
            "in variance).")
    n_seeds = rows[0]["n_seeds"]
    lines = [
        "### 2. Linear vs nonlinear stochastic RMS",
        "",
        "The linear stochastic figures of `analysis.analyse` (discrete Lyapunov equation, "
        "white rail velocity of intensity `q = 2 pi^2 A_r V_v` held per 1 ms sample) contain "
        + ("sensor noise too" if linear_includes_noise else
           "**rail roughness only, no sensor noise**")
        + ", while the env runs with sensor noise. Both effects are therefore separated: "
        "rail only (nonlinear run with noiseless sensors), sensor noise only (no track; "
        "linear: Lyapunov equation driven by the gap and flux noise, "
        "`report.linear_sensor_noise_rms`) and both (linear: root sum of squares). "
        f"Nonlinear: mean over {n_seeds} seeds of the per-episode RMS after "
        f"{TRANSIENT:g} s ± its standard error (std/sqrt(n)); rel. diff = "
        "(nonlinear - linear) / linear.",
        "",
        _table(head, body, "lllrrrr"),
        "",
        "What remains (generated):",
        "",
        *sentences,
        f"- Sampling error: each episode gives {EPISODE_DURATION - TRANSIENT:g} s of "
        "stationary response; the gap mode (outer loop ~2 Hz) is slow, so `gap_rms` has the "
        "largest standard error. More seeds (`--seeds`) shrink it as 1/sqrt(n).",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------- section 3
def _fault_tolerance(runner: Runner, seeds: list[int]) -> list[dict[str, Any]]:
    rows = []
    for sc_fault, sc_free in FAILURE_SCENARIOS.items():
        for ctrl in CONTROLLERS:
            res, recs = runner.run(ctrl, sc_fault, seeds, keep=True)
            _, free = runner.run(ctrl, sc_free, seeds, keep=True)
            dev = [max_deviation_after_onset(recs[s], free[s]) for s in seeds]
            delays = [r["detection_delay"] for r in res["per_seed"]]
            d = np.asarray([x for x in delays if x is not None and math.isfinite(x)])
            reasons: dict[str, int] = {}
            for r in res["per_seed"]:
                reason = r["termination_reason"] or ("survived" if r["survived"] else "?")
                reasons[reason] = reasons.get(reason, 0) + 1
            m = res["metrics"]
            rows.append({
                "scenario": sc_fault, "fault_free_scenario": sc_free, "controller": ctrl,
                "n_seeds": len(seeds), "survived": m["survived"],
                "detection_delay_mean": m["detection_delay"],
                "detection_delay_min": float(d.min()) if d.size else math.nan,
                "detection_delay_max": float(d.max()) if d.size else math.nan,
                "detected": int(d.size) if m["isolation_correct"] is not None else None,
                "isolation_correct": m["isolation_correct"],
                "max_dev_mean": float(np.mean(dev)), "max_dev_max": float(np.max(dev)),
                "max_dev_per_seed": dev, "outcomes": reasons,
            })
    return rows


def _false_alarms(runner: Runner, fa_seeds: list[int]) -> dict[str, Any]:
    tracks = []
    for sc in ("nominal-rough", "nominal-gradient", NOMINAL_BOTH):
        res, _ = runner.run("paper-ftc", sc, fa_seeds)
        alarms = int(sum(r["false_alarms"] for r in res["per_seed"]))
        episodes = int(sum(r["false_alarms"] > 0 for r in res["per_seed"]))
        seconds = float(sum(r["duration"] for r in res["per_seed"]))
        wrong_iso = int(sum(r["isolation_correct"] is False for r in res["per_seed"]))
        tracks.append({"scenario": res["scenario"], "n_seeds": len(fa_seeds), "alarms": alarms,
                       "episodes_with_alarm": episodes, "episode_seconds": seconds,
                       "isolations": wrong_iso})
    alarms = sum(t["alarms"] for t in tracks)
    seconds = sum(t["episode_seconds"] for t in tracks)
    return {"controller": "paper-ftc", "seeds": [fa_seeds[0], fa_seeds[-1]], "tracks": tracks,
            "alarms": alarms, "episode_seconds": seconds,
            "alarms_per_hour": alarms / seconds * 3600.0 if seconds else math.nan}


def _format_fault_tolerance(rows: list[dict[str, Any]], fa: dict[str, Any]) -> str:
    head = ["scenario", "controller", "survived", "detection delay [ms] mean (min-max)",
            "isolation correct", "max abs(G - G_fault-free) after onset [mm] mean (max)",
            "outcomes"]
    body = []
    for r in rows:
        if r["isolation_correct"] is None:
            delay, iso = "- (no FDI)", "-"
        elif r["detected"] == 0:
            delay, iso = "missed", _num(r["isolation_correct"], 2)
        else:
            delay = (f"{_num(r['detection_delay_mean'] * 1e3)} "
                     f"({_num(r['detection_delay_min'] * 1e3)}-"
                     f"{_num(r['detection_delay_max'] * 1e3)})")
            if r["detected"] < r["n_seeds"]:
                delay += f", {r['n_seeds'] - r['detected']} missed"
            iso = f"{r['isolation_correct']:.2f}"
        out = ", ".join(f"{k}: {v}" for k, v in sorted(r["outcomes"].items()))
        body.append([f"`{r['scenario']}`", r["controller"], f"{r['survived']:.2f}", delay, iso,
                     f"{_num(r['max_dev_mean'] * 1e3)} ({_num(r['max_dev_max'] * 1e3)})", out])
    fa_body = [[f"`{t['scenario']}`", str(t["n_seeds"]), _num(t["episode_seconds"], 4),
                str(t["alarms"]), str(t["episodes_with_alarm"]), str(t["isolations"])]
               for t in fa["tracks"]]
    fa_body.append(["**total**", str(sum(t["n_seeds"] for t in fa["tracks"])),
                    _num(fa["episode_seconds"], 4), str(fa["alarms"]),
                    str(sum(t["episodes_with_alarm"] for t in fa["tracks"])),
                    str(sum(t["isolations"] for t in fa["tracks"]))])
    n = rows[0]["n_seeds"]
    rate = (f"0 alarms in {_num(fa['episode_seconds'], 4)} episode-seconds; the resolution of "
            f"this check is one alarm in that time, {_num(3600.0 / fa['episode_seconds'], 3)} "
            "per hour of operation" if fa["alarms"] == 0 else
            f"{fa['alarms']} alarms in {_num(fa['episode_seconds'], 4)} episode-seconds, "
            f"{_num(fa['alarms_per_hour'], 3)} per hour of operation")
    lines = [
        "### 3. Fault tolerance: the source's gap-sensor failure (spec section 10)",
        "",
        f"At t = 1 s the gap sensor reads coloured noise around 0 m. Seeds 0..{n - 1}. "
        "Detection delay: first alarm at or after the onset; isolation correct: the gap "
        "sensor isolated at the end of the episode (`maglev_gym.evaluation.metrics`). The "
        "deviation "
        "compares the true gap after the onset with the same controller's run on the "
        "fault-free scenario with the same track and seed (identical rail and sensor noise "
        "up to the onset); for a lost suspension it stops at the termination.",
        "",
        _table(head, body, "llrrrrl"),
        "",
        f"False alarms of `paper-ftc` on fault-free runs, fresh seeds {fa['seeds'][0]}.."
        f"{fa['seeds'][1]} (the thresholds were calibrated on seeds 0-127 and validated on "
        "100000-100127 by `baselines.calibrate_fdi`); an alarm = a rising edge of the "
        "latched alarm, isolations = episodes ending with a sensor isolated:",
        "",
        _table(["track", "episodes", "episode-seconds", "alarms", "episodes with alarm",
                "isolations"], fa_body),
        "",
        f"Total: {rate}.",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------- section 4
_CAT_KEYS: tuple[tuple[str, str, float], ...] = (
    ("survived", "survived", 1.0), ("zddot_rms", "zddot_rms [m/s^2]", 1.0),
    ("gap_rms", "gap_rms [mm]", 1e3), ("gap_peak", "gap_peak [mm]", 1e3),
    ("u_peak", "u_peak [V]", 1.0), ("detection_delay", "detection_delay [ms]", 1e3),
    ("isolation_correct", "isolation_correct", 1.0),
)


def _catalogue(runner: Runner, scenarios: list[str], seeds: list[int]) -> list[dict[str, Any]]:
    out = []
    for i, sc in enumerate(scenarios):
        runner.log(f"[catalogue {i + 1}/{len(scenarios)}] {sc}")
        for ctrl in CONTROLLERS:
            out.append(runner.run(ctrl, sc, seeds)[0])
    return out


def _format_catalogue(results: list[dict[str, Any]]) -> str:
    head = ["scenario", "controller"] + [h for _, h, _ in _CAT_KEYS]
    body = []
    for r in results:
        m = r["metrics"]
        cells = [f"`{r['scenario']}`", r["policy"]]
        for key, _, sc in _CAT_KEYS:
            v = m.get(key)
            if key in ("survived", "isolation_correct"):
                cells.append("-" if v is None else f"{v:.2f}")
            else:
                cells.append(_num(None if v is None else v * sc))
        body.append(cells)
    n = results[0]["metrics"]["n_seeds"] if results else 0
    lines = [
        "### 4. Whole catalogue",
        "",
        f"Means over seeds 0..{n - 1} (`baselines.evaluate.evaluate`, definitions in "
        "`maglev_gym.evaluation.metrics`; RMS after the start-up transient; survived and "
        "isolation_correct are fractions of seeds; detection_delay is the mean over the "
        "seeds where the alarm sounded, '-' when it never did or there is no FDI). "
        "Environment defaults (sensor noise on). Fault-free rows: seeds 0..127 are the FDI's "
        "calibration seeds, so their false-alarm figures are in-sample (see table 3 for "
        "fresh seeds).",
        "",
        _table(head, body, "ll" + "r" * len(_CAT_KEYS)),
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------- section 5
def predict_cost(policy: Any, calls: int = 2000, repeats: int = 7,
                 scenario: str = "nominal-rough", dt: float = DT) -> dict[str, Any]:
    """Microseconds per ``policy.predict(obs)`` call for one env.

    Observations are recorded from a short closed-loop episode of ``scenario``
    (seed 0) and replayed, with the state passed back as in
    :mod:`maglev_gym.evaluation.rollout`.

    Args:
        policy: The policy.
        calls: Calls per repeat (>= 1).
        repeats: Timed repeats (>= 1); the first call sequence is warmed up once.
        scenario: Scenario the observations come from.
        dt: Control period [s].

    Returns:
        ``{"us_per_call_median", "us_per_call_min", "us_per_call_repeats", "calls",
        "repeats"}``.

    Raises:
        ReportError: ``calls`` or ``repeats`` < 1.
    """
    if calls < 1 or repeats < 1:
        raise ReportError(f"calls = {calls} and repeats = {repeats} must be >= 1")
    import gymnasium as gym

    env = gym.make("MaglevEMS-v0", disable_env_checker=True, dt=dt)
    try:
        obs, _ = env.reset(seed=0, options={"scenario": get_scenario(scenario)})
        trace = []
        state = None
        for k in range(calls):
            o = np.asarray(obs, dtype=np.float64)[None, :]
            trace.append(o)
            a, state = policy.predict(o, state=state, episode_start=np.array([k == 0]))
            obs, _, term, trunc, _ = env.step(np.asarray(a[0], dtype=np.float32))
            if term or trunc:
                obs, _ = env.reset(seed=0)
    finally:
        env.close()
    start = np.ones(1, dtype=bool)
    not_start = np.zeros(1, dtype=bool)

    def once() -> float:
        st = None
        t0 = time.perf_counter()
        for k, o in enumerate(trace):
            _, st = policy.predict(o, state=st, episode_start=start if k == 0 else not_start)
        return (time.perf_counter() - t0) / len(trace) * 1e6

    once()
    times = [once() for _ in range(repeats)]
    return {"us_per_call_median": float(np.median(times)), "us_per_call_min": float(min(times)),
            "us_per_call_repeats": times, "calls": calls, "repeats": repeats}


def _format_predict(rows: list[dict[str, Any]]) -> str:
    body = [[r["controller"], _num(r["us_per_call_median"]), _num(r["us_per_call_min"]),
             f"{r['repeats']} x {r['calls']}"] for r in rows]
    return "\n".join([
        "### 5. predict() cost",
        "",
        "Wall time of one `policy.predict(obs, state, episode_start)` call for one env "
        "(`obs` shape `(1, 3)`), replaying recorded observations; median and minimum over "
        "the repeats, on the machine of this run (see the JSON's `config.platform`).",
        "",
        _table(["controller", "us/call (median)", "us/call (min)", "repeats x calls"], body),
    ])


# -------------------------------------------------------------------- config
def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for dist in ("numpy", "scipy", "gymnasium", "numba", "control", "maglev-gym"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def _git_commit() -> str | None:
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("-dirty" if dirty else "")


def _jsonable_linear(lin: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in lin.items():
        if k == "poles":
            out[k] = [[float(z.real), float(z.imag)] for z in np.asarray(v)]
        else:
            out[k] = v
    return out


# ---------------------------------------------------------------------- main
def build_report(seeds: int = DEFAULT_SEEDS, fa_seeds: int = DEFAULT_FA_SEEDS,
                 scenarios: Sequence[str] | None = None, vector: bool = False,
                 transient: float = TRANSIENT, predict_calls: int = 2000,
                 predict_repeats: int = 7, log: Callable[[str], None] = _log
                 ) -> tuple[str, dict[str, Any]]:
    """Compute every table (module docstring).

    Args:
        seeds: Seeds ``0 .. seeds-1`` per scenario and controller.
        fa_seeds: Fault-free seeds per track for the false-alarm count.
        scenarios: Catalogue scenarios of table 4 (default: the whole catalogue).
        vector: Use the native vector env.
        transient: RMS transient [s].
        predict_calls, predict_repeats: Budget of the predict() timing.
        log: Progress sink.

    Returns:
        ``(markdown, data)``; ``data`` is the JSON object (config without wall time).

    Raises:
        ReportError: bad counts or an unknown scenario.
    """
    if seeds < 1 or fa_seeds < 1:
        raise ReportError(f"seeds = {seeds} and fa_seeds = {fa_seeds} must be >= 1")
    scen = list(list_scenarios() if scenarios is None else scenarios)
    for s in scen:
        try:
            get_scenario(s)
        except ScenarioError as exc:
            raise ReportError(str(exc)) from exc
    seed_list = list(range(seeds))
    fa_list = list(range(FA_SEED_OFFSET, FA_SEED_OFFSET + fa_seeds))
    runner = Runner(vector=vector, transient=transient, log=log)
    t_start = time.perf_counter()

    log("[1/5] linear analysis (discrete and continuous)")
    linear = analyse(PAPER_GAINS, dt=DT, time="discrete")
    linear_cont = analyse(PAPER_GAINS, dt=DT, time="continuous")
    lin_noise = linear_sensor_noise_rms(PAPER_GAINS, dt=DT)
    if not math.isclose(lin_noise["u_noise_rms"], linear["u_noise_rms"], rel_tol=1e-6):
        raise ReportError("linear sensor-noise RMS disagrees with analysis.analyse: "
                          f"{lin_noise['u_noise_rms']} vs {linear['u_noise_rms']}")
    half = TrackSpec(mode="stochastic", roughness=0.5 * TrackSpec().roughness)
    from baselines.analysis import stochastic_rms_batch

    half_q = {k: float(v[0]) for k, v in
              stochastic_rms_batch(PAPER_GAINS, dt=DT, track=half).items()}
    requirements = Requirements()

    log("[1/5] reproduction runs")
    repro, repro_extra = _reproduction(runner, seed_list, linear, requirements)
    log("[2/5] stochastic agreement")
    agree = _agreement(runner, seed_list, linear, lin_noise)
    log("[3/5] fault tolerance")
    ft = _fault_tolerance(runner, seed_list)
    log(f"[3/5] false alarms ({fa_seeds} fresh seeds per track)")
    fa = _false_alarms(runner, fa_list)
    log(f"[4/5] catalogue ({len(scen)} scenarios x {len(CONTROLLERS)} controllers)")
    cat = _catalogue(runner, scen, seed_list)
    log("[5/5] predict() cost")
    cost = []
    for ctrl in CONTROLLERS:
        c = predict_cost(make_policy(ctrl, dt=DT), predict_calls, predict_repeats)
        c["controller"] = ctrl
        cost.append(c)
        log(f"  {ctrl}: {c['us_per_call_median']:.1f} us/call")

    md = "\n\n".join([
        "## Results: the published baseline",
        f"Generated by `python -m baselines.report` (seeds 0..{seeds - 1}"
        f"{', vector env' if vector else ''}); every number below is computed by the code, "
        "none typed by hand. Run configuration (seeds, versions, date, commit) in the "
        "JSON's `config`.",
        _format_reproduction(repro, repro_extra, linear, linear_cont, seeds, half_q),
        _format_agreement(agree, linear_includes_noise=False),
        _format_fault_tolerance(ft, fa),
        _format_catalogue(cat),
        _format_predict(cost),
    ]) + "\n"
    config = {
        "seeds": seed_list[:1] + seed_list[-1:], "n_seeds": seeds,
        "fa_seeds": [fa_list[0], fa_list[-1]], "n_fa_seeds": fa_seeds,
        "scenarios": scen, "controllers": list(CONTROLLERS), "vector": vector,
        "transient": transient, "dt": DT, "gains": PAPER_GAINS.to_dict(),
        "requirements": requirements.to_dict(), "sensors": SensorSpec().to_dict(),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "git_commit": _git_commit(), "versions": _versions(),
        "platform": {"system": platform.platform(), "machine": platform.machine(),
                     "cpu_count": os.cpu_count()},
        "argv": sys.argv, "n_runs": runner.n_runs,
        "compute_s": time.perf_counter() - t_start,
    }
    repro_json = []
    for r in repro:
        repro_json.append({**r, "limit": list(r["limit"]) if isinstance(r["limit"], tuple)
                           else r["limit"]})
    data = {
        "config": config, "linear": _jsonable_linear(linear),
        "linear_continuous": _jsonable_linear(linear_cont),
        "linear_sensor_noise_only": lin_noise, "linear_half_intensity": half_q,
        "reproduction": repro_json,
        "reproduction_figures": {k: v for k, v in repro_extra.items()
                                 if not k.startswith("verdict")},
        "stochastic_agreement": agree, "fault_tolerance": ft, "false_alarms": fa,
        "catalogue": cat, "predict_cost": cost, "markdown": md,
    }
    return md, data


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m baselines.report",
        description="Generate the README's result tables for the published baseline.")
    p.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, metavar="N",
                   help=f"seeds 0..N-1 per scenario and controller (default {DEFAULT_SEEDS})")
    p.add_argument("--fa-seeds", type=int, default=DEFAULT_FA_SEEDS, metavar="M",
                   help=f"fresh fault-free seeds per track for the false-alarm count "
                        f"(default {DEFAULT_FA_SEEDS}, from {FA_SEED_OFFSET})")
    p.add_argument("--scenarios", nargs="+", metavar="NAME",
                   help="catalogue scenarios of the whole-catalogue table (default: all)")
    p.add_argument("--out", metavar="PATH", help="write the Markdown here (atomic)")
    p.add_argument("--json", metavar="PATH", help="write the data and config as JSON (atomic)")
    p.add_argument("--vector", action="store_true",
                   help="run the seeds together on the native vector env (faster)")
    p.add_argument("--transient", type=float, default=TRANSIENT, metavar="T",
                   help=f"start-up transient [s] excluded from RMS figures (default {TRANSIENT})")
    p.add_argument("--predict-calls", type=int, default=2000, metavar="K",
                   help="predict() calls per timing repeat (default 2000)")
    p.add_argument("--predict-repeats", type=int, default=7, metavar="R",
                   help="timing repeats (default 7)")
    return p


def main(argv: Sequence[str] | None = None) -> tuple[str, dict[str, Any]]:
    """Run the CLI (module docstring); returns ``(markdown, data)``.

    Raises:
        SystemExit: bad arguments, with the reason on stderr.
    """
    parser = _parser()
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds}: must be an integer >= 1")
    if args.fa_seeds < 1:
        parser.error(f"--fa-seeds {args.fa_seeds}: must be an integer >= 1")
    if not (math.isfinite(args.transient) and 0 <= args.transient < EPISODE_DURATION):
        parser.error(f"--transient {args.transient}: must be in [0, {EPISODE_DURATION:g})")
    if args.predict_calls < 1 or args.predict_repeats < 1:
        parser.error("--predict-calls and --predict-repeats must be >= 1")
    t0 = time.perf_counter()
    try:
        md, data = build_report(args.seeds, args.fa_seeds, args.scenarios, args.vector,
                                args.transient, args.predict_calls, args.predict_repeats)
    except ReportError as exc:
        parser.error(str(exc))
    data["config"]["argv"] = ["python", "-m", "baselines.report",
                              *(sys.argv[1:] if argv is None else list(argv))]
    data["config"]["wall_s"] = time.perf_counter() - t0
    print(md, end="")
    if args.out:
        print(f"wrote {atomic_write_text(args.out, md)}")
    if args.json:
        path = write_json(data, args.json)
        print(f"wrote {path}; the run's configuration (seeds, numpy/gymnasium/... versions, "
              "date, commit) is under its \"config\" key")
    else:
        print("(no --json: the run's configuration is recorded only in the JSON output)")
    _log(f"report done in {time.perf_counter() - t0:.1f} s")
    return md, data


if __name__ == "__main__":
    main()
