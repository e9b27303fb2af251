"""Evaluation plots (PNG, matplotlib Agg) of recorded episodes.

:func:`make_plots` draws, for one or more policies (seed 0 of each scenario):

a. ``deterministic_response.png``: gap deviation and applied control voltage
   ``u - u_o`` against time on ``nominal-gradient``, one line per policy (the
   source's deterministic-response figures).
b. ``{label}_gap_errors.png``: measured minus estimated gap and measured minus
   calculated gap on ``nominal-gradient`` and ``nominal-rough``. The estimate
   is the policy's ``gap_estimated`` signal; the calculated gap is the policy's
   ``gap_calculated`` signal or, if it exposes none, the magnet law
   ``G_o B_o I / (I_o B)`` applied to the measured current and flux
   (:attr:`~maglev_gym.evaluation.rollout.EpisodeRecord.calculated_gap`).
c. ``{label}_gap_signals_failure.png``: measured, estimated and calculated gap
   on ``paper-gap-failure-gradient`` (gap sensor failing at 1 s), and the true gap.
d. ``{label}_fault_vs_nominal.png``: true gap with the fault
   (``paper-gap-failure-gradient`` / ``-rough``) and without it
   (``nominal-gradient`` / ``-rough``).

Curves that need a signal the policy does not expose are left out, with a
note in the plot and in the returned notes; a plot with nothing to draw is
skipped. Files are written atomically (saved to a temporary file in the same
folder, then ``os.replace``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.evaluation.rollout import EpisodeRecord
from maglev_gym.io import atomic_path

__all__ = [
    "PLOT_SCENARIOS",
    "save_figure",
    "plot_deterministic",
    "plot_gap_errors",
    "plot_gap_signals",
    "plot_fault_vs_nominal",
    "make_plots",
]

PLOT_SCENARIOS: tuple[str, ...] = (
    "nominal-gradient",
    "nominal-rough",
    "paper-gap-failure-gradient",
    "paper-gap-failure-rough",
)
"""Scenarios the plots need (seed 0)."""

RecordGetter = Callable[[str, str], EpisodeRecord]
"""``get(label, scenario) -> EpisodeRecord`` (seed 0, signals recorded)."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | Path) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically and close it; returns the path."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight")
    finally:
        _pyplot().close(fig)
    return Path(path)


def _estimated(rec: EpisodeRecord) -> np.ndarray | None:
    return rec.signals.get("gap_estimated")


def _calculated(rec: EpisodeRecord) -> tuple[np.ndarray | None, str]:
    if "gap_calculated" in rec.signals:
        return rec.signals["gap_calculated"], "policy"
    return rec.calculated_gap, "from measured I, B"


def _mm(x: np.ndarray) -> np.ndarray:
    return 1e3 * np.asarray(x)


_STYLES = ("-", "--", "-.", ":")


def _legend_outside(ax: Any, **kw: Any) -> None:
    """The legend right of the axes, off the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False,
              **kw)


def _line_style(k: int, noisy: bool = False) -> dict[str, Any]:
    """Line ``k`` of several that may coincide: the first widest and solid, later ones
    thinner and dashed on top, so every one stays visible where they overlap. A ``noisy``
    trace keeps solid lines (dashes vanish in noise) and draws later ones thinner and
    translucent instead."""
    if noisy:
        return {"ls": "-", "lw": max(0.4, 1.4 - 0.5 * k), "zorder": 2 + k,
                "alpha": 1.0 if k == 0 else 0.65, "color": f"C{k % 10}"}
    return {"ls": _STYLES[k % len(_STYLES)], "lw": max(0.9, 2.6 - 0.6 * k), "zorder": 2 + k,
            "color": f"C{k % 10}"}


def plot_deterministic(records: Mapping[str, EpisodeRecord], path: str | Path) -> Path:
    """(a) Gap deviation [mm] and ``u - u_o`` [V] vs time, one line per policy label
    (distinct widths and dashes, so policies with identical responses stay visible)."""
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    for k, (label, rec) in enumerate(records.items()):
        ax1.plot(rec.t, _mm(rec.gap_deviation), label=label, **_line_style(k))
        ax2.plot(rec.t, rec.voltage - rec.u_o, label=label, **_line_style(k, noisy=True))
    scen = next(iter(records.values())).scenario if records else ""
    ax1.set_ylabel("gap deviation G - G_o [mm]")
    ax2.set_ylabel("voltage u - u_o [V]")
    ax2.set_xlabel("time [s]")
    ax1.set_title(f"Deterministic response: fault-free reference run ({scen}, seed 0)")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    _legend_outside(ax1)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_gap_errors(records: Mapping[str, EpisodeRecord], label: str,
                    path: str | Path) -> tuple[Path | None, list[str]]:
    """(b) Measured - estimated and measured - calculated gap [mm], one panel per scenario.

    Returns:
        ``(path or None if nothing could be drawn, notes)``.
    """
    notes: list[str] = []
    plt = _pyplot()
    # one panel per error and scenario: overlaid, the noisier error hid the other
    fig, axes = plt.subplots(len(records), 2, sharex=True, figsize=(11, 3 * len(records)),
                             squeeze=False)
    drawn = False
    for row, (scen, rec) in zip(axes, records.items(), strict=True):
        meas = rec.measured_gap
        if meas is None:
            notes.append(f"{label}/{scen}: observations not recorded")
            continue
        est = _estimated(rec)
        calc, how = _calculated(rec)
        for ax, other, name in ((row[0], est, "estimated"), (row[1], calc, f"calculated ({how})")):
            if other is None:
                ax.text(0.5, 0.5, f"policy exposes no {name.split()[0]} gap", ha="center",
                        va="center", transform=ax.transAxes)
                notes.append(f"{label}/{scen}: no {name} gap; measured - {name} not drawn")
            else:
                err = _mm(meas - other)
                rms_err = float(np.sqrt(np.nanmean(err * err)))
                ax.plot(rec.t, err, lw=0.6, label=f"rms {rms_err:.3f} mm")
                _legend_outside(ax, fontsize="small")
                drawn = True
            ax.set_title(f"{label}, {scen}: measured - {name}", fontsize="medium")
            ax.grid(True, alpha=0.3)
        row[0].set_ylabel("error [mm]")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.tight_layout()
    if not drawn:
        plt.close(fig)
        return None, notes
    return save_figure(fig, path), notes


def plot_gap_signals(rec: EpisodeRecord, label: str,
                     path: str | Path) -> tuple[Path | None, list[str]]:
    """(c) Measured, estimated, calculated, used and true gap [mm] on the gap-failure
    scenario; beneath, each gap signal's error against the true gap in a panel of its
    own (on top of each other they hide one another)."""
    notes: list[str] = []
    meas = rec.measured_gap
    if meas is None:
        return None, [f"{label}/{rec.scenario}: observations not recorded"]
    est = _estimated(rec)
    if est is None:
        notes.append(f"{label}/{rec.scenario}: no 'gap_estimated' signal; estimate not drawn")
    calc, how = _calculated(rec)
    signals = [(name, sig) for name, sig in (
        ("estimated (Kalman)", est), (f"calculated ({how})", calc),
        ("used by controller", rec.signals.get("gap_used"))) if sig is not None]
    plt = _pyplot()
    fig, axes = plt.subplots(1 + len(signals), 1, sharex=True,
                             figsize=(8, 4 + 1.8 * len(signals)), squeeze=False,
                             gridspec_kw={"height_ratios": [3] + [1.6] * len(signals)})
    ax = axes[0, 0]
    ax.plot(rec.t, _mm(meas), label="measured", lw=0.8, color="0.55")
    for k, (name, sig) in enumerate(signals):
        ax.plot(rec.t, _mm(sig), label=name, lw=1.0, color=f"C{k}", ls=("-", "--", ":")[k % 3])
    ax.plot(rec.t, _mm(rec.gap), label="true", color="k", lw=1.2)
    for k, (name, sig) in enumerate(signals):
        axe = axes[1 + k, 0]
        err = _mm(np.asarray(sig) - rec.gap)
        rms_err = float(np.sqrt(np.nanmean(err * err)))
        axe.plot(rec.t, err, lw=0.6, color=f"C{k}", label=f"{name} - true: rms {rms_err:.3f} mm")
        axe.axhline(0.0, color="k", lw=0.5)
        axe.set_ylabel("error [mm]")
        _legend_outside(axe, fontsize="small")
        axe.sharey(axes[1, 0])
    for a in axes[:, 0]:
        if np.isfinite(rec.fault_onset):
            a.axvline(rec.fault_onset, color="r", ls=":", label="fault onset" if a is ax else None)
        a.grid(True, alpha=0.3)
    end = f"; {rec.termination_reason} at {rec.t[-1]:.3f} s" if rec.terminated else ""
    ax.set_title(f"{label}: gap signals on {rec.scenario}{end}")
    axes[-1, 0].set_xlabel("time [s]")
    ax.set_ylabel("gap [mm]")
    _legend_outside(ax, fontsize="small")
    fig.tight_layout()
    return save_figure(fig, path), notes


def plot_fault_vs_nominal(pairs: Mapping[str, tuple[EpisodeRecord, EpisodeRecord]], label: str,
                          path: str | Path) -> Path:
    """(d) True gap [mm] with and without the fault; ``pairs[track] = (faulty, nominal)``."""
    plt = _pyplot()
    # the two gaps, and beneath their difference: where the fault is tolerated the two
    # curves coincide and the difference is the only thing that shows
    fig, axes = plt.subplots(2 * len(pairs), 1, sharex=True, figsize=(8, 5 * len(pairs)),
                             squeeze=False, gridspec_kw={"height_ratios": [3, 2] * len(pairs)})
    for j, (track, (faulty, nominal)) in enumerate(pairs.items()):
        ax, axd = axes[2 * j, 0], axes[2 * j + 1, 0]
        ax.plot(nominal.t, _mm(nominal.gap), label=f"{nominal.scenario} (no fault)", lw=1.6)
        end = f", {faulty.termination_reason}" if faulty.terminated else ""
        ax.plot(faulty.t, _mm(faulty.gap), label=f"{faulty.scenario}{end}", lw=0.9, ls="--")
        n = min(faulty.t.size, nominal.t.size)
        axd.plot(faulty.t[:n], _mm(faulty.gap[:n] - nominal.gap[:n]), color="C3", lw=0.8)
        axd.axhline(0.0, color="k", lw=0.5)
        for a in (ax, axd):
            if np.isfinite(faulty.fault_onset):
                a.axvline(faulty.fault_onset, color="r", ls=":", label="fault onset")
            a.grid(True, alpha=0.3)
        ax.set_title(f"{label}: true gap, {track} track, with its fault-free reference run")
        ax.set_ylabel("gap G [mm]")
        _legend_outside(ax, fontsize="small")
        axd.set_ylabel("faulty - fault-free [mm]")
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    return save_figure(fig, path)


def _safe(label: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label)


REFERENCE_SCENARIOS = ("nominal-gradient", "nominal-rough", "paper-gap-failure-gradient",
                       "paper-gap-failure-rough")
"""Scenarios the plots run (seed 0) for every policy, whatever was evaluated."""


def make_plots(labels: list[str], get: RecordGetter, out_dir: str | Path,
               evaluated: Sequence[str] | None = None) -> tuple[list[Path], list[str]]:
    """Draw plots (a)-(d) (module docstring) for the policies ``labels``.

    Args:
        labels: Policy display labels (file name prefixes).
        get: ``get(label, scenario)`` -> seed-0 record with signals (e.g. a cache
            around :func:`maglev_gym.evaluation.rollout.rollout`).
        out_dir: Output folder (created).
        evaluated: The scenarios the table scored; the plots' own runs beyond them
            (:data:`REFERENCE_SCENARIOS`, fault-free references included) are named in a
            note.

    Returns:
        ``(paths written, notes on what was added or skipped)``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    notes: list[str] = []
    extra = [s for s in REFERENCE_SCENARIOS if evaluated is None or s not in evaluated]
    if extra:
        ref = [x for x in extra if x.startswith("nominal")]
        notes.append(f"the plots add their own seed-0 runs of {', '.join(extra)} for every "
                     "policy" + (f" ({', '.join(ref)}: fault-free references)" if ref else ""))
    paths.append(plot_deterministic({lb: get(lb, "nominal-gradient") for lb in labels},
                                    out / "deterministic_response.png"))
    for lb in labels:
        name = _safe(lb)
        p, n = plot_gap_errors({s: get(lb, s) for s in ("nominal-gradient", "nominal-rough")},
                               lb, out / f"{name}_gap_errors.png")
        notes += n
        if p is None:
            notes.append(f"{lb}: gap-error plot skipped (no signals)")
        else:
            paths.append(p)
        p, n = plot_gap_signals(get(lb, "paper-gap-failure-gradient"), lb,
                                out / f"{name}_gap_signals_failure.png")
        notes += n
        if p is not None:
            paths.append(p)
        pairs = {
            "gradient": (get(lb, "paper-gap-failure-gradient"), get(lb, "nominal-gradient")),
            "rough": (get(lb, "paper-gap-failure-rough"), get(lb, "nominal-rough")),
        }
        paths.append(plot_fault_vs_nominal(pairs, lb, out / f"{name}_fault_vs_nominal.png"))
    return paths, notes
