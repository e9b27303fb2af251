"""Calibrate the FDI thresholds of :mod:`baselines.fdi` from fault-free runs.

Method (``python -m baselines.calibrate_fdi [--seeds N --out PATH --controller C]``):

1. **Calibration runs.** ``N`` fault-free episodes (default 128, 5 s each, seeds
   ``0 .. N-1``) on each of three tracks: ``nominal-rough`` (roughness),
   ``nominal-gradient`` (5 % gradient) and ``both`` (their sum, the track of
   the single-fault catalogue scenarios), on the nonlinear plant
   (the benchmark's own loop, :func:`maglev_gym.evaluation.rollout_stream`,
   with a step observer collecting the residuals; default sensor noise; float32
   actions as in every evaluation; each seed's plant drifted within the
   stated range, ``R_factor`` 0.9-1.4 and payload -20..+20 kg, every
   combination of :data:`R_FACTORS` x :data:`PAYLOADS` equally often,
   :func:`drift_params`)
   with the paper controller (or ``--controller``: ``paper`` or a controller
   JSON file) closed-loop through :class:`~baselines.fdi.FaultTolerantGap`
   with detection disabled (so the loop runs in its healthy mode, the vote of
   eq. 12, the mode in which the detector must stay quiet).
2. **Thresholds.** For each smoothed residual (``r_me``, ``r_mc``, ``r_ec`` [m],
   circuit ``r_u`` [V]) the largest ``|s|`` over all calibration
   episode-steps, times a safety factor (default 1.5). Persistence (5 samples
   for the gap tests, 20 for the circuit test) and the smoothing time
   constants are fixed design inputs (they set the outlier rejection and the
   detection delay), stored with the result.
3. **Validation.** ``N`` further fault-free episodes per track on fresh seeds
   (``seed_offset + 0 .. N-1``, default offset 100000) with the thresholds
   active; every episode with an alarm counts as a false alarm. The stated
   target is no false alarm in the validation set, i.e. a false-alarm rate
   below ``1 / (validated hours)``; the achieved count, the checked
   episode-seconds and the rate (alarms per hour of operation) are stored.

The output JSON holds ``thresholds`` (read by
:meth:`baselines.fdi.FDIThresholds.load`), ``inputs``, ``calibration``
(per-track maxima and quantiles) and ``validation``; it is written atomically.

**Other designs.** The shared default file (``baselines/data/fdi_thresholds.json``)
belongs to the paper controller. For another controller write its own file,
e.g. ``python -m baselines.calibrate_fdi --controller results/tune-controller/selected.json
--out results/tune-controller/fdi_thresholds.json``, and use it with
``make_policy("ftc:<controller>@<thresholds file>")`` or
``ftc_controller(..., thresholds=<file>)``. ``--out`` is then required (the
default file is not overwritten with another design's thresholds).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from baselines.controllers import PAPER_GAINS, ClassicalGains, load_controller
from baselines.fdi import (
    THRESHOLDS_PATH,
    FaultTolerantGap,
    FDIError,
    FDIThresholds,
    ftc_controller,
)
from maglev_gym.evaluation import StepSample, rollout_stream
from maglev_gym.io import write_json
from maglev_gym.scenarios import Scenario, get_scenario

__all__ = ["TRACKS", "R_FACTORS", "PAYLOADS", "track_options", "track_scenario",
           "drift_params", "residual_maxima", "calibrate", "main"]

TRACKS: tuple[str, ...] = ("nominal-rough", "nominal-gradient", "both")
"""Fault-free calibration tracks (catalogue names, and ``both`` = the summed track)."""

R_FACTORS: tuple[float, ...] = tuple(float(x) for x in np.linspace(0.9, 1.4, 6))
"""Coil-resistance factors the calibration runs cycle through (the stated drift range)."""
PAYLOADS: tuple[float, ...] = tuple(float(x) for x in np.linspace(-20.0, 20.0, 5))
"""Payloads [kg] the calibration runs cycle through (the stated range)."""

_KEYS = ("residual_me", "residual_mc", "residual_ec", "residual_circuit")
_TH = ("h_me", "h_mc", "h_ec", "h_u")


def track_options(track: str) -> dict[str, Any]:
    """Reset options of a calibration track.

    Raises:
        FDIError: unknown track.
    """
    if track not in TRACKS:
        raise FDIError(f"calibration track {track!r} unknown; allowed: {list(TRACKS)}")
    return {"track": "both"} if track == "both" else {"scenario": track}


def track_scenario(track: str, n_steps: int, dt: float = 1e-3) -> Scenario:
    """The fault-free scenario of a calibration track, ``n_steps`` long.

    Raises:
        FDIError: unknown track.
    """
    opts = track_options(track)
    data = (get_scenario(opts["scenario"]).to_dict() if "scenario" in opts
            else {"version": 1, "track": {"mode": "both"}})
    data.update(name=f"calibration-{track}", duration=n_steps * dt, faults=[],
                description=f"fault-free FDI calibration run, track {track}")
    return Scenario.from_dict(data)


def drift_params(seed: int, r_factors: tuple[float, ...] = R_FACTORS,
                 payloads: tuple[float, ...] = PAYLOADS) -> dict[str, float]:
    """The plant drift of a calibration seed: ``R_factor`` cycles through ``r_factors``
    and, every ``len(r_factors)`` seeds, ``payload`` through ``payloads`` (every
    combination once per ``len(r_factors) * len(payloads)`` consecutive seeds)."""
    out: dict[str, float] = {}
    if r_factors:
        out["R_factor"] = r_factors[seed % len(r_factors)]
    if payloads:
        out["payload"] = payloads[(seed // max(len(r_factors), 1)) % len(payloads)]
    return out


def _gains(controller: ClassicalGains | str | Path) -> ClassicalGains:
    if isinstance(controller, ClassicalGains):
        return controller
    try:
        return load_controller(controller).gains
    except ValueError as exc:
        raise FDIError(f"controller {str(controller)!r}: {exc}") from exc


def residual_maxima(track: str, seeds: int, seed0: int, thresholds: FDIThresholds,
                    n_steps: int = 5000, batch: int = 1024,
                    controller: ClassicalGains | str | Path = PAPER_GAINS,
                    r_factors: tuple[float, ...] = R_FACTORS,
                    payloads: tuple[float, ...] = PAYLOADS) -> dict[str, np.ndarray]:
    """Per-episode maxima of the smoothed residuals and the alarms, fault-free.

    Args:
        track: One of :data:`TRACKS`.
        seeds: Number of episodes (seeds ``seed0 .. seed0 + seeds - 1``).
        seed0: First seed.
        thresholds: Thresholds the FDI runs with.
        n_steps: Steps per episode.
        batch: Envs stepped together.
        controller: Gains, ``"paper"`` or a controller JSON file (default the
            paper gains).
        r_factors, payloads: The plant drift range (:func:`drift_params`; empty
            tuples: the nominal plant).

    Returns:
        ``{residual key: (seeds,) max |s|, "alarm": (seeds,) bool,
        "terminated": (seeds,) bool}``.
    """
    gains = _gains(controller)
    # the resistance estimate's start-up window, shortened for short (test) runs so
    # that the circuit residuals are seen at all
    r_learn = min(FaultTolerantGap.R_LEARN, 0.5 * n_steps * 1e-3)
    pol = ftc_controller(gains, thresholds=thresholds, r_learn=r_learn)
    scenario = track_scenario(track, n_steps)
    out: dict[str, list[np.ndarray]] = {k: [] for k in (*_KEYS, "alarm", "terminated")}
    done = 0
    while done < seeds:
        n = min(batch, seeds - done)
        obs = _ResidualMaxima(n, n_steps)
        seeds_b = list(range(seed0 + done, seed0 + done + n))
        scs = [scenario.replace(params={**scenario.params,
                                        **drift_params(sd, r_factors, payloads)})
               for sd in seeds_b]
        summaries, _ = rollout_stream(pol, scs, seeds_b, observers=[obs],
                                      transient=0.0)  # no RMS used
        for r, k in enumerate(_KEYS):
            out[k].append(obs.max[r])
        out["alarm"].append(obs.alarm)
        out["terminated"].append(np.array([e.terminated for e in summaries]))
        done += n
    return {k: np.concatenate(v) for k, v in out.items()}


class _ResidualMaxima:
    """Step observer: per-env maxima of ``|residual|`` and the alarm after ``n_steps`` steps.

    The residuals after control step ``k`` count while the episode survives step
    ``k + 1``, which the next sample tells, so they are held for one sample.
    """

    def __init__(self, n: int, n_steps: int) -> None:
        self.n_steps = n_steps
        self.max = np.zeros((len(_KEYS), n))
        self.alarm = np.zeros(n, dtype=bool)
        self.alive = np.ones(n, dtype=bool)
        self.held: list[np.ndarray] | None = None

    def __call__(self, sample: StepSample) -> None:
        if self.held is not None:
            reason = sample.info.get("termination_reason")
            if reason is not None:
                self.alive &= np.asarray(reason) == ""
            for r, held in enumerate(self.held):
                np.maximum(self.max[r], np.where(self.alive, held, 0.0), out=self.max[r])
            self.held = None
        if sample.k < self.n_steps:
            self.held = [np.abs(sample.signals[key]) for key in _KEYS]
        if sample.k == self.n_steps - 1:
            self.alarm[:] = sample.diagnosis.alarm


def calibrate(seeds: int = 128, safety: float = 1.5, seed_offset: int = 100000,
              base: FDIThresholds | None = None, n_steps: int = 5000,
              verbose: bool = True,
              controller: ClassicalGains | str | Path = PAPER_GAINS,
              r_factors: tuple[float, ...] = R_FACTORS,
              payloads: tuple[float, ...] = PAYLOADS) -> dict[str, Any]:
    """Run the calibration and validation of the module docstring.

    Args:
        seeds: Episodes per track, for calibration and again for validation.
        safety: Threshold = ``safety`` x max fault-free ``|s|``.
        seed_offset: First validation seed.
        base: Fixed design inputs (time constants, persistence); default
            :class:`FDIThresholds` defaults.
        n_steps: Steps per episode (5000 = 5 s at 1 kHz).
        verbose: Print progress.
        controller: The closed loop's controller: gains, ``"paper"`` or a
            controller JSON file (default the paper gains).
        r_factors, payloads: The plant drift the runs cycle through
            (:func:`drift_params`; default the stated range, ``R_factor``
            0.9-1.4 and payload -20..+20 kg; empty: the nominal plant).

    Returns:
        The JSON-ready result dict.

    Raises:
        FDIError: bad arguments.
    """
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 1_000_000:
        raise FDIError(f"seeds = {seeds!r} must be an integer in [1, 1000000]")
    if not (isinstance(safety, (int, float)) and math.isfinite(safety) and safety >= 1.0):
        raise FDIError(f"safety = {safety!r} must be a finite number >= 1")
    gains = _gains(controller)
    ctrl_name = ("paper" if gains == PAPER_GAINS else
                 str(controller) if isinstance(controller, (str, Path)) else "custom gains")
    base = base or FDIThresholds()
    off = base.to_dict()
    off.update(h_me=1.0, h_mc=1.0, h_ec=1.0, h_u=1e12)
    disabled = FDIThresholds.from_dict(off)
    dt = 1e-3
    calib: dict[str, Any] = {}
    overall = np.zeros(len(_KEYS))
    for track in TRACKS:
        res = residual_maxima(track, seeds, 0, disabled, n_steps, controller=gains,
                              r_factors=r_factors, payloads=payloads)
        if res["terminated"].any():
            raise FDIError(f"fault-free calibration run lost suspension on {track!r}")
        m = np.array([res[k].max() for k in _KEYS])
        overall = np.maximum(overall, m)
        calib[track] = {
            k: {"max": float(res[k].max()), "p50": float(np.quantile(res[k], 0.5)),
                "p99": float(np.quantile(res[k], 0.99))}
            for k in _KEYS
        }
        if verbose:
            print(f"calibration {track}: max |s| me/mc/ec [m] = {m[:3]}, circuit [V] = {m[3]:.3g}")
    th = base.to_dict()
    th.update({t: float(safety * overall[r]) for r, t in enumerate(_TH)})
    thresholds = FDIThresholds.from_dict(th)
    validation: dict[str, Any] = {}
    total_alarms = 0
    total_s = 0.0
    for track in TRACKS:
        res = residual_maxima(track, seeds, seed_offset, thresholds, n_steps,
                              controller=gains, r_factors=r_factors, payloads=payloads)
        n_al = int(res["alarm"].sum())
        secs = seeds * n_steps * dt
        total_alarms += n_al
        total_s += secs
        validation[track] = {"episodes": seeds, "episode_seconds": secs, "alarms": n_al,
                             "terminated": int(res["terminated"].sum())}
        if verbose:
            print(f"validation {track}: {n_al} alarms in {secs:.0f} episode-seconds")
    hours = total_s / 3600.0
    validation["total"] = {
        "episode_seconds": total_s,
        "alarms": total_alarms,
        "false_alarms_per_hour": total_alarms / hours,
        "upper_bound_per_hour_if_zero": (1.0 / hours) if total_alarms == 0 else None,
    }
    return {
        "thresholds": thresholds.to_dict(),
        "units": {"h_me": "m", "h_mc": "m", "h_ec": "m", "h_u": "V", "tau_gap": "s",
                  "tau_u": "s", "persistence": "samples", "persistence_u": "samples"},
        "method": ("threshold = safety x max over all fault-free calibration episode-steps of "
                   f"the smoothed residual |s|; fault-free closed loop ({ctrl_name} gains, FDI "
                   "vote eq. 12, detection disabled) on the nonlinear vector env; validation on "
                   "fresh seeds with the thresholds active (an alarm = a false alarm)"),
        "target": "no false alarm in the validation set (rate < 1 / validated hours)",
        "inputs": {"controller": ctrl_name, "gains": gains.to_dict(),
                   "seeds_per_track": seeds, "calibration_seeds": [0, seeds - 1],
                   "validation_seeds": [seed_offset, seed_offset + seeds - 1],
                   "tracks": list(TRACKS), "safety_factor": safety, "n_steps": n_steps,
                   "dt": dt, "sensor_noise": "env default (1.5e-4 m, 0.01 T, 0.1 A)",
                   "plant_drift": {"R_factor": list(r_factors), "payload_kg": list(payloads),
                                   "rule": "seed i: R_factor[i % len], payload[(i // "
                                           "len(R_factor)) % len] (every combination equally "
                                           "often)"},
                   "design_inputs": {k: th[k] for k in ("tau_gap", "tau_u", "persistence",
                                                        "persistence_u")}},
        "calibration": calib,
        "validation": validation,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m baselines.calibrate_fdi", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=128, help="episodes per track (default 128)")
    ap.add_argument("--safety", type=float, default=1.5, help="safety factor (default 1.5)")
    ap.add_argument("--seed-offset", type=int, default=100000, help="first validation seed")
    ap.add_argument("--out", type=Path, required=True,
                    help="output JSON (required: nothing is written into the installed "
                         f"package; the shipped thresholds are baselines/data/"
                         f"{THRESHOLDS_PATH.name})")
    ap.add_argument("--controller", default="paper",
                    help="closed-loop controller: 'paper' (default) or a controller JSON file")
    args = ap.parse_args(argv)
    try:
        result = calibrate(args.seeds, args.safety, args.seed_offset,
                           controller=args.controller)
    except FDIError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_json(result, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
