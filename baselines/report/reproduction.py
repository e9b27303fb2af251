"""Table 1: reproduction of the published controller (package docstring, section 1)."""

from __future__ import annotations

from typing import Any

from baselines.analysis import Requirements, check_requirements
from baselines.report.markdown import SCALE, UNITS, fmt_num, limit_text, md_table
from baselines.report.runner import (
    DETERMINISTIC_KEYS,
    DT,
    NO_TRACK,
    STOCHASTIC_KEYS,
    Runner,
    mean_se,
)
from maglev_gym.evaluation import EpisodeRecord
from maglev_gym.evaluation.evaluate import NOISELESS
from maglev_gym.evaluation.metrics import TRANSIENT, aggregate, settling_time, window_rms

__all__ = ["SOURCE_FIGURES"]

SOURCE_FIGURES: dict[str, tuple[float, str]] = {
    "zddot_rms": (0.26, "0.26"),
    "i_rms": (1.0, "~1"),
    "u_noise_rms": (25.0, "~25"),
}
"""The source's published figures for its selected controller (docs/model.md §8.1)."""


def _no_track_u_rms(rec: EpisodeRecord, transient: float) -> float:
    return window_rms(rec.t, rec.voltage - rec.u_o, transient)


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


def reproduction_rows(runner: Runner, seeds: list[int], linear: dict[str, Any],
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
            "requirement": req, "key": key, "quantity": label, "unit": UNITS[key],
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
            "requirement": None, "key": key, "quantity": label, "unit": UNITS[key],
            "limit": None, "source": src[0], "source_text": src[1], "linear": linear[key],
            "nonlinear": nl[key], "nonlinear_noiseless": nl_q.get(key) if key == "i_rms"
            else None, "basis": None, "value_judged": None, "met": None,
            "met_linear": None, "met_noiseless": None,
        })
    extra = {"nonlinear": nl, "nonlinear_noiseless": nl_q, "u_noise_rms_se": u_noise_se,
             "u_noise_rms_per_seed": u_noise, "judged_figures": judged,
             "verdict": verdict, "verdict_linear": verdict_lin, "verdict_noiseless": verdict_q}
    return rows, extra


def format_reproduction(rows: list[dict[str, Any]], extra: dict[str, Any],
                         linear: dict[str, Any], linear_cont: dict[str, Any],
                         n_seeds: int, half_q: dict[str, float]) -> str:
    head = ["quantity", "unit", "limit", "source", "ours: linear (discrete, 1 ms)",
            "ours: nonlinear, sensor noise on (env default)", "ours: nonlinear, noiseless sensors",
            "judged on", "met"]
    body = []
    for r in rows:
        sc = SCALE.get(r["key"], 1.0)
        lim = "-" if r["limit"] is None else limit_text(r["limit"], sc)
        nl = fmt_num(None if r["nonlinear"] is None else r["nonlinear"] * sc)
        nlq = fmt_num(None if r["nonlinear_noiseless"] is None else r["nonlinear_noiseless"] * sc)
        if r["key"] == "settling_time":
            nlq += f" ({fmt_num(extra['nonlinear_noiseless']['settling_time_no_floor'])} " \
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
                     fmt_num(r["linear"] * sc), nl if r["basis"] != "linear" else "-",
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
        f"Published controller (docs/model.md §8.1) at the env's control period of "
        f"{DT * 1e3:g} ms. "
        f"Nonlinear columns: means over seeds 0..{n_seeds - 1} of the `MaglevEMS-v0` time "
        "history (RMS after the "
        f"{TRANSIENT:g} s start-up transient); stochastic figures from `nominal-rough`, "
        "peak/settling figures from `nominal-gradient`. 'Sensor noise on' is the env as it "
        "runs (default sensor noise); 'noiseless sensors' sets every sensor's noise std to 0. "
        "Margins and bandwidths are judged on the linear analysis, the time-response "
        "requirements on the nonlinear env with sensor noise on; bounds as in docs/model.md §7 "
        "(`Requirements()` defaults, bandwidth = loop crossover frequency).",
        "",
        md_table(head, body, "llllrrrll"),
        "",
        "Notes (generated):",
        "",
        f"- `u_noise_rms`, nonlinear: RMS of `u - u_o` after {TRANSIENT:g} s in a run with no "
        "track input (track mode `none`) and default sensor noise, so every voltage "
        f"variation is caused by sensor noise (± standard error "
        f"{fmt_num(extra['u_noise_rms_se'], 2)} V over {n_seeds} seeds); linear: discrete "
        "Lyapunov equation driven by white gap and flux noise of the env's per-sample std.",
        f"- Inner loop measured as the closed-loop -3 dB bandwidth instead of the crossover: "
        f"{fmt_num(linear['inner_bw3db_hz'])} Hz, also below the 50-100 Hz band; the bound is "
        "kept as specified and reported missed.",
        f"- Continuous-time linear analysis of the same design: zddot_rms "
        f"{fmt_num(linear_cont['zddot_rms'])} m/s^2, i_rms {fmt_num(linear_cont['i_rms'])} A, "
        f"u_noise_rms {fmt_num(linear_cont['u_noise_rms'])} V, "
        f"PM {fmt_num(linear_cont['pm'])} deg, "
        f"inner crossover {fmt_num(linear_cont['inner_crossover_hz'])} Hz: sampling at 1 ms does "
        "not explain the gap to the source's figures.",
        f"- Ride quality: ours {fmt_num(linear['zddot_rms'])} m/s^2 (linear) against the source's "
        f"{SOURCE_FIGURES['zddot_rms'][1]}. RMS scales with the square root of the roughness "
        "intensity; with half our intensity (`q = pi^2 A_r V_v`, e.g. a single- vs "
        "double-sided PSD factor of 2) the linear figures would be zddot_rms "
        f"{fmt_num(half_q['zddot_rms'])} m/s^2 and i_rms {fmt_num(half_q['i_rms'])} A. This is a "
        "hypothesis about the source's convention; our default (docs/model.md §5, "
        "`q = 2 pi^2 A_r V_v`) is kept.",
        "- Control noise: the source does not state its sensor noise levels; ours (env "
        "default: gap 0.15 mm, flux 0.01 T per sample) give the figure above, and it scales "
        "linearly with them.",
        "- Sensor noise inflates the nonlinear `u_peak` (sample-to-sample voltage jumps of "
        "the PI's direct feedthrough); the noiseless column is the deterministic response the "
        "linear analysis predicts.",
    ]
    return "\n".join(lines)
