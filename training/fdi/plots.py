"""Figures of the learned-vs-voting comparison (:mod:`training.fdi.evaluate`).

``roc.png`` (per-step ROC of each method's detection score), ``delays.png``
(detection-delay distributions per method), ``confusion.png`` (first-diagnosis
sensor confusion of each method) and ``episode.png`` (one faulty test episode:
residuals, the learned class probabilities and both methods' isolations on
one time axis). Written atomically.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.io import atomic_path
from training.fdi.dataset import SplitArrays
from training.fdi.features import CLASSES, FEATURES, SENSORS

__all__ = ["write_plots"]


def _save(fig: Any, path: Path) -> str:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return str(path)


def _pick_episode(arrays: SplitArrays, prefer: str = "drift") -> int:
    for e, ep in enumerate(arrays.episodes):
        if ep["fault_type"] == prefer and ep["fault_sensor"] == "flux" and ep["n_faults"] == 1:
            return e
    for e, ep in enumerate(arrays.episodes):
        if ep["n_faults"]:
            return e
    return 0


def write_plots(out: str | Path, arrays: SplitArrays, voting: list[dict[str, Any]],
                learned: list[dict[str, Any]], res: dict[str, Any], name: str) -> list[str]:
    """Write the four figures into ``out``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    methods = res["methods"]
    fig, ax = plt.subplots(figsize=(5, 4.5))
    for m, r in methods.items():
        ax.plot(r["roc"]["fpr"], r["roc"]["tpr"], label=f"{m} (AUC {r['roc']['auc']:.3f})")
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    ax.set(xlabel="false-positive rate (healthy samples)", ylabel="true-positive rate "
           "(faulty samples)", title=f"Per-step detection ROC, {res['split']} split")
    ax.legend(loc="lower right", fontsize=8)
    paths.append(_save(fig, out / "roc.png"))
    fig, ax = plt.subplots(figsize=(6, 4))
    for m, r in methods.items():
        d = np.asarray(r["delays"]) * 1e3
        if d.size:
            ax.hist(d, bins=np.logspace(0, 4, 40), alpha=0.5, label=f"{m} (median "
                    f"{np.median(d):.0f} ms)")
    ax.set_xscale("log")
    ax.set(xlabel="detection delay [ms]", ylabel="episodes", title="Detection delays")
    ax.legend(fontsize=8)
    paths.append(_save(fig, out / "delays.png"))
    fig, axes = plt.subplots(1, len(methods), figsize=(6 * len(methods), 3.8))
    for ax, (m, r) in zip(np.atleast_1d(axes), methods.items(), strict=True):
        conf = r["confusion"]["sensor_first"]
        cols = sorted({c for row in conf.values() for c in row})
        rows = [s for s in SENSORS if s in conf]
        mat = np.array([[conf[a].get(c, 0) for c in cols] for a in rows])
        ax.imshow(mat, cmap="Blues")
        for i in range(len(rows)):
            for j in range(len(cols)):
                ax.text(j, i, str(mat[i, j]), ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right", fontsize=7)
        ax.set_yticks(range(len(rows)), rows)
        ax.set(title=f"{m}: first diagnosis", ylabel="true sensor")
    fig.tight_layout()
    paths.append(_save(fig, out / "confusion.png"))
    e = _pick_episode(arrays)
    sl = arrays.episode(e)
    t = np.arange(sl.stop - sl.start) * 1e-3
    ep = arrays.episodes[e]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    f = arrays.features[sl]
    for c in ("s_me", "s_mc", "s_ec"):
        axes[0].plot(t, f[:, FEATURES.index(c)], lw=0.8, label=c)
    ax2 = axes[0].twinx()
    ax2.plot(t, f[:, FEATURES.index("s_u")], "k", lw=0.6, alpha=0.6, label="s_u [V]")
    axes[0].set(ylabel="gap residuals [mm]",
                title=f"Test episode {ep['episode']}: {ep['fault_type']} on "
                      f"{ep['fault_sensor']} at {ep['fault_onset']:.2f} s")
    axes[0].legend(fontsize=7, loc="upper left")
    p = learned[e]["probs"]
    for j, s in enumerate(SENSORS):
        axes[1].plot(t, 1 - p[:, j, 0], lw=0.8, label=f"P(fault) {s}")
    j = SENSORS.index(ep["fault_sensor"]) if ep["fault_sensor"] in SENSORS else 0
    for c in range(1, len(CLASSES)):
        if p[:, j, c].max() > 0.2:
            axes[1].plot(t, p[:, j, c], ":", lw=0.8, label=f"P({CLASSES[c]}) {SENSORS[j]}")
    axes[1].set(ylabel="learned probabilities", ylim=(-0.02, 1.02))
    axes[1].legend(fontsize=7, loc="upper left")
    for off, (m, tr) in enumerate((("voting", voting[e]), (name, learned[e]))):
        for jj, s in enumerate(SENSORS):
            axes[2].fill_between(t, off * 4 + jj, off * 4 + jj + 0.8 * tr["isolated"][:, jj],
                                 step="post", alpha=0.6, label=f"{m}: {s}")
    axes[2].axvline(ep["fault_onset"], color="r", lw=0.8)
    axes[2].set(xlabel="t [s]", ylabel="isolated", yticks=[])
    axes[2].legend(fontsize=6, ncol=2, loc="upper left")
    fig.tight_layout()
    paths.append(_save(fig, out / "episode.png"))
    return paths
