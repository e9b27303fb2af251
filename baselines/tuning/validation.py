"""The tuned designs on the nonlinear env: :func:`validate_controller`, :func:`validate_kalman`.

Both read the run's folder (``pareto.json``, ``selected.json``, written by
:func:`baselines.tuning.outputs.write_outputs`) and write ``validation.json``
(and ``validation.csv``, ``estimate_failure.png``) next to them.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.controllers import GAIN_FIELDS, PAPER_GAINS, ClassicalGains
from baselines.tuning.controller_problem import ControllerProblem
from baselines.tuning.deploy import DesignBatch
from baselines.tuning.kalman_problem import KalmanProblem
from baselines.tuning.outputs import gains_of, write_csv
from maglev_gym.io import atomic_path, write_json

__all__ = [
    "linear_with_noise",
    "validate_controller",
    "validate_kalman",
    "plot_estimate_failure",
]


def _noise_free_sensors():
    from maglev_gym.sensors import SensorSpec

    return SensorSpec(gap_noise=0.0, flux_noise=0.0, current_noise=0.0, accel_noise=0.0)


def linear_with_noise(gains: np.ndarray, problem: ControllerProblem) -> dict[str, np.ndarray]:
    """Linear discrete stationary RMS of ``zddot``, ``i``, ``gap`` under the rough track
    **plus** the sensors' noise (what the env with its default sensors gives), batched:
    :func:`baselines.analysis.sensor_noise_rms_batch` with the problem's track."""
    from baselines.analysis import sensor_noise_rms_batch

    c = problem.config
    f = sensor_noise_rms_batch(gains, problem.params, c.dt, problem.sensors, "discrete",
                               c.method, track=problem.stochastic_track)
    return {k: f[k] for k in ("zddot_rms", "i_rms", "gap_rms")}


_ROUGH = ("zddot_rms", "i_rms", "gap_rms")
_GRAD = ("gap_peak", "u_peak", "settling_time")


def _env_figures(gain_list: Sequence[ClassicalGains], problem: ControllerProblem, n_seeds: int,
                 seed0: int, noisy: bool) -> list[dict[str, float]]:
    """Nonlinear env figures of each design (rough: mean over seeds; gradient: one run
    without noise, several with), through :func:`maglev_gym.evaluation.rollout_vector`."""
    from baselines.controllers import ClassicalController
    from maglev_gym.evaluation.rollout import rollout_vector

    c = problem.config
    kw: dict[str, Any] = {"dt": c.dt}
    if not noisy:
        kw["sensors"] = _noise_free_sensors()
    ctrls = [ClassicalController(g, problem.params, c.dt, method=c.method) for g in gain_list]
    out: list[dict[str, float]] = [{} for _ in gain_list]
    for scen, keys, S in (("nominal-rough", _ROUGH, n_seeds),
                          ("nominal-gradient", _GRAD, n_seeds if noisy else 1)):
        pol = DesignBatch(ctrls, S)
        seeds = list(range(seed0, seed0 + S * len(ctrls)))
        recs = rollout_vector(pol, scen, seeds, env_kwargs=kw, record_signals=False)
        for d in range(len(ctrls)):
            ms = [r.metrics(**({} if noisy else {"settle_floor": 0.0}))
                  for r in recs[d * S:(d + 1) * S]]
            for k in keys:
                out[d][k] = float(np.mean([m[k] for m in ms]))
            out[d]["survived_" + scen] = bool(all(m["survived"] for m in ms))
    return out


def validate_controller(problem: ControllerProblem, out_dir: str | Path, n_seeds: int = 4,
                        seed0: int = 1000, headline_seeds: int = 16) -> dict[str, Any]:
    """Validate the Pareto set (``<out>/pareto.json``) on the nonlinear env.

    Every front design, the selected and the published one are run on
    ``nominal-rough`` (``n_seeds`` seeds each; ``zddot_rms``, ``i_rms``,
    ``gap_rms``) and ``nominal-gradient`` (``gap_peak``, ``u_peak``,
    ``settling_time``) **without sensor noise**, against the tuner's linear
    discrete figures (relative differences reported). The selected and the
    published design are also run with the env's default sensor noise
    (``headline_seeds`` common seeds) against the linear figures with noise.
    Writes ``validation.json`` and ``validation.csv``.
    """
    out = Path(out_dir)
    front = json.loads((out / "pareto.json").read_text())["designs"]
    selected = json.loads((out / "selected.json").read_text())
    gains = [gains_of(r) for r in front]
    t0 = time.perf_counter()
    env = _env_figures(gains, problem, n_seeds, seed0, noisy=False)
    rows = []
    keys = _ROUGH + _GRAD
    for r, e in zip(front, env, strict=True):
        row = {n: r[n] for n in GAIN_FIELDS}
        for k in keys:
            lin = r[k]
            row[f"linear_{k}"] = lin
            row[f"env_{k}"] = e[k]
            row[f"reldiff_{k}"] = (e[k] - lin) / lin if lin else math.nan
        row["survived"] = e["survived_nominal-rough"] and e["survived_nominal-gradient"]
        rows.append(row)
    rel = {k: np.array([row[f"reldiff_{k}"] for row in rows]) for k in keys}
    stats = {k: {"mean": float(np.nanmean(v)), "mean_abs": float(np.nanmean(np.abs(v))),
                 "max_abs": float(np.nanmax(np.abs(v)))} for k, v in rel.items()}
    # headline: selected vs published, common seeds, noise-free and with the env's noise
    sel_g = ClassicalGains.from_dict(selected["gains"])
    pair = [sel_g, PAPER_GAINS]
    lin = problem.rows(problem.x_from_gains(np.stack([g.as_array() for g in pair])))
    lin_noise = linear_with_noise(np.stack([g.as_array() for g in pair]), problem)
    env_clean = _env_figures(pair, problem, headline_seeds, seed0, noisy=False)
    env_noisy = _env_figures(pair, problem, headline_seeds, seed0, noisy=True)
    headline = {}
    for j, name in enumerate(("selected", "published")):
        headline[name] = {
            "gains": pair[j].to_dict(),
            "linear": {k: lin[j][k] for k in keys},
            "env_noise_free": {k: env_clean[j][k] for k in keys},
            "linear_with_sensor_noise": {k: float(v[j]) for k, v in lin_noise.items()},
            "env_with_sensor_noise": {k: env_noisy[j][k] for k in keys},
            "survived": bool(env_noisy[j]["survived_nominal-rough"]
                             and env_noisy[j]["survived_nominal-gradient"]),
        }
    res = {"n_designs": len(rows), "n_seeds_per_design": n_seeds,
           "headline_seeds": headline_seeds, "seed0": seed0,
           "note": "front: env without sensor noise (settling band floor 0, as the linear "
                   "analysis); reldiff = (env - linear) / linear",
           "reldiff_stats": stats, "all_survived": bool(all(r["survived"] for r in rows)),
           "headline": headline, "wall_s": time.perf_counter() - t0}
    write_csv(rows, out / "validation.csv")
    write_json(res, out / "validation.json")
    return res


def _offline_estimate(r: Any, kf: Any) -> np.ndarray:
    """Gap-deviation estimate [m] of ``kf`` run offline on a record's current, flux and voltage."""
    obs = np.asarray(r.obs, dtype=float)
    volt = np.asarray(r.voltage, dtype=float)
    x = np.zeros((1, 3))
    est = np.zeros(obs.shape[0])
    for k in range(1, obs.shape[0]):
        x = kf.step(x, obs[k:k + 1], volt[k])
        est[k] = x[0, 2]
    return est


def _iae_env(records: Sequence[Any], kf: Any, transient: float) -> float:
    """Mean relative IAE of the offline Kalman gap estimate over records (``t >= transient``)."""
    vals = []
    for r in records:
        est = _offline_estimate(r, kf)
        g = np.asarray(r.gap, dtype=float) - float(r.G_o)
        m = np.asarray(r.t) >= transient
        vals.append(np.abs(g[m] - est[m]).sum() / np.abs(g[m]).sum())
    return float(np.mean(vals))


def validate_kalman(problem: KalmanProblem, out_dir: str | Path, n_seeds: int = 8,
                    seed0: int = 1000) -> dict[str, Any]:
    """Validate the selected and the default ``W`` on the nonlinear env.

    The loop runs with the problem's controller on the measured gap; the filter
    runs offline on the recorded current, flux and applied voltage.
    ``nominal-gradient`` without sensor noise (deterministic IAE over the whole
    episode), ``nominal-rough`` with the env's sensor noise times
    ``noise_scale`` (stochastic IAE after the 0.5 s start-up, mean over
    ``n_seeds``). Writes ``validation.json``.
    """
    from dataclasses import replace

    from baselines.controllers import ClassicalController
    from baselines.kalman import SteadyStateKalman, default_W
    from maglev_gym.evaluation.rollout import rollout_vector

    out = Path(out_dir)
    selected = json.loads((out / "selected.json").read_text())
    t0 = time.perf_counter()
    ctrl = ClassicalController(problem.gains, problem.params, problem.dt, method=problem.method)
    base = {"dt": problem.dt}
    grad = rollout_vector(ctrl, "nominal-gradient", [seed0],
                          env_kwargs={**base, "sensors": _noise_free_sensors()})
    rough = rollout_vector(ctrl, "nominal-rough", list(range(seed0, seed0 + n_seeds)),
                           env_kwargs={**base, "sensors": replace(problem.sensors)})
    res: dict[str, Any] = {"n_seeds": n_seeds, "seed0": seed0,
                           "noise_scale": problem.noise_scale}
    for name, W in (("selected", np.diag(selected["W"])), ("default_W", default_W())):
        kf = SteadyStateKalman(problem.params, problem.dt, W=W, V=problem.V)
        lin = problem.rows(problem.x_from_W(W))[0]
        res[name] = {"W": np.diag(W).tolist(),
                     "linear": {"det_iae": lin["det_iae"], "sto_iae": lin["sto_iae"]},
                     "env": {"det_iae": _iae_env(grad, kf, 0.0),
                             "sto_iae": _iae_env(rough, kf, 0.5)}}
    res["estimate_failure_png"] = str(plot_estimate_failure(
        {name: SteadyStateKalman(problem.params, problem.dt, W=W, V=problem.V)
         for name, W in (("tuned W", np.diag(selected["W"])), ("default W", default_W()))},
        out / "estimate_failure.png", problem.dt))
    res["wall_s"] = time.perf_counter() - t0
    write_json(res, out / "validation.json")
    return res


def plot_estimate_failure(filters: dict[str, Any], path: str | Path, dt: float = 1e-3,
                          seed: int = 0) -> Path:
    """The Kalman gap estimates in the source's gap-sensor failure (docs/model.md §8.4).

    ``paper-ftc`` keeps the suspension on ``paper-gap-failure-gradient``; each
    filter of ``filters`` runs offline on the recorded current, flux and
    applied voltage (it never uses the failing gap sensor). Top: true,
    measured and estimated gaps; below: each filter's estimation error in a panel of
    its own. Written atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from maglev_gym.evaluation.registry import make_policy
    from maglev_gym.evaluation.rollout import rollout

    rec = rollout(make_policy("paper-ftc", dt=dt), "paper-gap-failure-gradient", seed,
                  env_kwargs={"dt": dt})
    t = np.asarray(rec.t)
    g = (np.asarray(rec.gap) - rec.G_o) * 1e3
    # one error panel per filter: overlaid, the noisier error hid the other
    n_f = len(filters)
    fig, axes = plt.subplots(1 + n_f, 1, figsize=(8, 3.5 + 2.2 * n_f), sharex=True,
                             gridspec_kw={"height_ratios": [3] + [2] * n_f})
    ax1 = axes[0]
    ax1.plot(t, (np.asarray(rec.measured_gap) - rec.G_o) * 1e3, lw=0.6, color="0.6",
             label="measured (sensor fails at 1 s)")
    ax1.plot(t, g, color="k", lw=1.5, label="true")
    for k, (name, kf) in enumerate(filters.items()):
        est = _offline_estimate(rec, kf) * 1e3
        ax1.plot(t, est, lw=1.0, ls=("-", "--", ":")[k % 3], color=f"C{k}",
                 label=f"Kalman estimate, {name}")
        ax = axes[1 + k]
        ax.plot(t, est - g, lw=0.6, color=f"C{k}",
                label=f"{name}: rms {np.sqrt(np.mean((est - g) ** 2)):.3f} mm")
        ax.set_ylabel("estimate - true [mm]")
        ax.legend(fontsize=8, loc="upper right")
    ax1.axvline(1.0, color="r", ls=":", lw=1)
    ax1.set_ylabel("gap deviation G - G_o [mm]")
    ax1.set_ylim(-20, 12)
    ax1.legend(fontsize=8, loc="lower left")
    ax1.set_title("paper-gap-failure-gradient (paper-ftc in the loop, seed 0)")
    axes[-1].set_xlabel("time [s]")
    for ax in axes[1:]:
        ax.sharey(axes[1])
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path
