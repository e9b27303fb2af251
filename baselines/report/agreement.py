"""Table 2: linear vs nonlinear stochastic RMS (package docstring, section 2)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from baselines.analysis import sensor_noise_rms_batch
from baselines.controllers import PAPER_GAINS, ClassicalGains
from baselines.report.markdown import SCALE, UNITS, fmt_num, fmt_pct, fmt_pm, md_table
from baselines.report.runner import DT, NO_TRACK, STOCHASTIC_KEYS, Runner, mean_se, rel_diff
from maglev_gym.evaluation.evaluate import NOISELESS
from maglev_gym.evaluation.metrics import TRANSIENT
from maglev_gym.params import EMSParams
from maglev_gym.scenarios import EPISODE_DURATION
from maglev_gym.sensors import SensorSpec

__all__ = ["linear_sensor_noise_rms"]


def linear_sensor_noise_rms(gains: ClassicalGains = PAPER_GAINS,
                            params: EMSParams | None = None, dt: float = DT,
                            sensors: SensorSpec | None = None) -> dict[str, float]:
    """Stationary RMS caused by white gap and flux sensor noise alone (discrete, linear).

    One design's :func:`baselines.analysis.sensor_noise_rms_batch` (the closed
    loop driven by the noise ``[n_gap, n_flux]`` of per-sample std
    ``sensors.gap_noise``, ``sensors.flux_noise``: ``X = A X A' + B_n S B_n'``).

    Returns:
        ``zddot_rms`` [m/s^2], ``i_rms`` [A], ``gap_rms`` [m] (true gap) and
        ``u_noise_rms`` [V] (equals :func:`baselines.analysis.noise_rms_batch`).
    """
    f = sensor_noise_rms_batch(gains, params, dt, sensors, "discrete")
    return {"zddot_rms": float(f["zddot_rms"][0]), "i_rms": float(f["i_rms"][0]),
            "gap_rms": float(f["gap_rms"][0]), "u_noise_rms": float(f["u_rms"][0])}


def agreement_rows(runner: Runner, seeds: list[int], linear: dict[str, Any],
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


def format_agreement(rows: list[dict[str, Any]], linear_includes_noise: bool) -> str:
    head = ["figure", "unit", "input", "linear (discrete Lyapunov)",
            "nonlinear (mean ± s.e.)", "rel. diff", "diff / s.e."]
    body = []
    for r in rows:
        sc = SCALE.get(r["figure"], 1.0)
        body.append([r["figure"], UNITS[r["figure"]], r["input"], fmt_num(r["linear"] * sc, 4),
                     fmt_pm(r["nonlinear_mean"] * sc, r["nonlinear_se"] * sc, 4),
                     fmt_pct(r["rel_diff"]), fmt_num(r["diff_in_se"], 2)])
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
                   f"{fmt_num(a['nonlinear_pooled'] * SCALE.get(key, 1.0), 4)})")
        else:
            why = "(standard error not available with one seed)"
        add = math.hypot(a["nonlinear_mean"], n["nonlinear_mean"])
        sentences.append(
            f"- `{key}`: rail only, nonlinear vs linear {fmt_pct(a['rel_diff'])} ({why}). With "
            "sensor noise on the nonlinear figure changes by "
            f"{fmt_pct(rel_diff(c['nonlinear_mean'], a['nonlinear_mean']))} (linear: "
            f"{fmt_pct(rel_diff(c['linear'], a['linear']))}; different realisations, since "
            "the noise changes the loop); root-sum-square of the two separate nonlinear runs "
            f"{fmt_num(add * SCALE.get(key, 1.0), 4)} vs the combined run "
            f"{fmt_num(c['nonlinear_mean'] * SCALE.get(key, 1.0), 4)} (independent inputs add "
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
        md_table(head, body, "lllrrrr"),
        "",
        "What remains (generated):",
        "",
        *sentences,
        f"- Sampling error: each episode gives {EPISODE_DURATION - TRANSIENT:g} s of "
        "stationary response; the gap mode (outer loop ~2 Hz) is slow, so `gap_rms` has the "
        "largest standard error. More seeds (`--seeds`) shrink it as 1/sqrt(n).",
    ]
    return "\n".join(lines)
