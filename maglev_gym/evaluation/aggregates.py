"""Normalised scores and their aggregates over scenarios, as the RL-benchmark literature
reports them (Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice":
the ``rliable`` figures), computed with ``scipy.stats``.

**Tasks.** A *task* is one scenario of the catalogue, or one scenario family of a split
(:func:`scenario_family`: the fault type and sensor of the episode's faults, or
``fault-free``); its *runs* are the task's episodes (seeds).

**Normalised score** of a policy on task ``j``: its per-episode figure ``x`` mapped by
the task's references, ``(x - S_low,j) / (S_high,j - S_low,j)``, where ``S_low,j`` and
``S_high,j`` are the means of the low and high reference on the same episodes (the
benchmark: ``paper`` = 0, no fault tolerance; ``oracle-ftc`` = 1, the published FTC with
ground-truth isolation). The task's score is the mean over its episodes. A task where
the references do not differ (``|S_high - S_low| <= rel_tol * max(|S_high|, |S_low|)``,
and for survival, where both survive the same share) has no scale: it is **left out**
and listed with the reason (:func:`normalise`).

**Aggregates** over the kept tasks:

* **IQM**: the interquartile mean of the task scores, ``scipy.stats.trim_mean(scores,
  0.25)`` (the mean of the middle 50 %; for fewer than 4 tasks nothing is trimmed);
* **stratified-bootstrap 95 % CI** (:func:`bootstrap_ci`): ``scipy.stats.bootstrap``
  with one sample per task: each task's episodes are resampled with replacement
  independently of the other tasks' (the stratified bootstrap; tasks of different
  sizes are fine), the statistic recomputed, percentile interval; a task with a
  single episode is resampled as itself;
* **probability of improvement** ``P(X > Y)`` over a baseline (:func:`probability_of_improvement`):
  the mean over tasks of ``P(x > y) + P(x = y) / 2`` for ``x`` an episode figure of
  the policy and ``y`` one of the baseline on the same task (the Mann-Whitney
  statistic divided by ``n m``), with its stratified-bootstrap CI;
* **performance profile** (:func:`performance_profile`): the fraction of tasks whose
  score exceeds ``tau``, over a grid of ``tau``; :func:`plot_performance_profiles`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.errors import MaglevGymError

__all__ = ["AggregateError", "REL_TOL", "CONFIDENCE", "N_RESAMPLES", "iqm", "normalise",
           "bootstrap_ci", "probability_of_improvement", "performance_profile",
           "plot_performance_profiles", "scenario_family", "score_summary"]

REL_TOL = 0.01
"""A task is left out when its references differ by at most this fraction of the larger."""
CONFIDENCE = 0.95
N_RESAMPLES = 2000
"""Bootstrap resamples (fixed seed: the same figures every run)."""


class AggregateError(MaglevGymError, ValueError):
    """Bad input to an aggregate: empty sets, mismatched tasks, non-finite scores."""


def _arr(x: Any, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size == 0:
        raise AggregateError(f"{what} is empty")
    if not np.isfinite(a).all():
        raise AggregateError(f"{what} has non-finite values: {a[~np.isfinite(a)][:3]}")
    return a


def iqm(scores: Any) -> float:
    """Interquartile mean, ``scipy.stats.trim_mean(scores, 0.25)``.

    Raises:
        AggregateError: empty or non-finite scores.
    """
    from scipy.stats import trim_mean

    return float(trim_mean(_arr(scores, "scores"), 0.25))


def normalise(figures: Mapping[str, Sequence[float]], low: Mapping[str, Sequence[float]],
              high: Mapping[str, Sequence[float]], rel_tol: float = REL_TOL
              ) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Per-episode normalised scores of one policy, per task (module docstring).

    Args:
        figures: ``{task: per-episode figures}`` of the policy.
        low, high: The same for the references scored 0 and 1 (every task of
            ``figures`` must be there).
        rel_tol: See :data:`REL_TOL`.

    Returns:
        ``({kept task: normalised per-episode scores}, {left-out task: reason})``.

    Raises:
        AggregateError: a task missing from a reference, or non-finite figures.
    """
    kept: dict[str, np.ndarray] = {}
    left: dict[str, str] = {}
    for task, xs in figures.items():
        if task not in low or task not in high:
            raise AggregateError(f"task {task!r} has no reference figures")
        x = _arr(xs, f"figures of {task!r}")
        lo = float(np.mean(_arr(low[task], f"low reference of {task!r}")))
        hi = float(np.mean(_arr(high[task], f"high reference of {task!r}")))
        if abs(hi - lo) <= rel_tol * max(abs(hi), abs(lo)) or hi == lo:
            left[task] = f"references do not differ (low {lo:.4g}, high {hi:.4g})"
            continue
        kept[task] = (x - lo) / (hi - lo)
    return kept, left


def _strata(tasks: Sequence[np.ndarray]) -> list[np.ndarray]:
    # scipy needs two observations a sample; resampling {x} is resampling {x, x}
    return [np.repeat(t, 2) if t.size == 1 else t for t in tasks]


def bootstrap_ci(tasks: Sequence[Any], statistic: Callable[..., Any] | None = None,
                 confidence: float = CONFIDENCE, n_resamples: int = N_RESAMPLES,
                 seed: int = 0) -> tuple[float, float, float]:
    """Point estimate and stratified-bootstrap CI of a statistic of per-task runs.

    Args:
        tasks: One array of run scores per task (sizes may differ).
        statistic: ``statistic(*task_arrays, axis) -> value`` vectorised over
            ``axis`` (default: the IQM of the task means).
        confidence: Confidence level.
        n_resamples: Bootstrap resamples.
        seed: Seed of the resampling generator.

    Returns:
        ``(estimate, low, high)``.

    Raises:
        AggregateError: no task, an empty or non-finite task.
    """
    from scipy.stats import bootstrap, trim_mean

    arrs = [_arr(t, f"task {i}") for i, t in enumerate(tasks)]
    if not arrs:
        raise AggregateError("bootstrap_ci needs at least one task")

    def iqm_of_means(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        means = np.stack([np.mean(s, axis=axis) for s in samples], axis=0)
        return trim_mean(means, 0.25, axis=0)

    stat = statistic or iqm_of_means
    est = float(stat(*arrs, axis=-1))
    if all(np.ptp(a) == 0 for a in arrs):  # nothing to resample: the estimate is exact
        return est, est, est
    res = bootstrap(_strata(arrs), stat, n_resamples=n_resamples, confidence_level=confidence,
                    method="percentile", vectorized=True, rng=np.random.default_rng(seed))
    ci = res.confidence_interval
    return est, float(ci.low), float(ci.high)


def _poi_one(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``P(x > y) + P(x = y)/2`` along the last axis (batched)."""
    gt = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    eq = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return gt + 0.5 * eq


def probability_of_improvement(x_tasks: Sequence[Any], y_tasks: Sequence[Any],
                               confidence: float = CONFIDENCE,
                               n_resamples: int = N_RESAMPLES, seed: int = 0
                               ) -> tuple[float, float, float]:
    """``P(X > Y)`` of a policy ``X`` over a baseline ``Y`` averaged over tasks, with CI.

    Args:
        x_tasks, y_tasks: Per task (same order, same count), the run scores of the
            policy and of the baseline.

    Returns:
        ``(estimate, low, high)`` (stratified bootstrap: every task's runs of each
        policy resampled independently).

    Raises:
        AggregateError: different task counts, empty or non-finite tasks.
    """
    xs = [_arr(t, f"policy task {i}") for i, t in enumerate(x_tasks)]
    ys = [_arr(t, f"baseline task {i}") for i, t in enumerate(y_tasks)]
    if len(xs) != len(ys) or not xs:
        raise AggregateError(f"{len(xs)} policy tasks and {len(ys)} baseline tasks: need the "
                             "same tasks, at least one")
    k = len(xs)

    def stat(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        vals = [_poi_one(np.moveaxis(samples[i], axis, -1), np.moveaxis(samples[k + i], axis, -1))
                for i in range(k)]
        return np.mean(np.stack(vals, axis=0), axis=0)

    return bootstrap_ci(xs + ys, stat, confidence, n_resamples, seed)


PROFILE_TAUS: tuple[float, ...] = tuple(float(t) for t in np.linspace(-0.5, 1.5, 201))
"""The ``tau`` grid the leaderboard draws performance profiles on (normalised score)."""


def performance_profile(task_scores: Any, taus: Any) -> np.ndarray:
    """Fraction of tasks whose score exceeds each ``tau`` (``(len(taus),)``).

    Raises:
        AggregateError: empty or non-finite scores.
    """
    s = _arr(task_scores, "task scores")
    t = np.asarray(taus, dtype=np.float64).reshape(-1)
    return (s[None, :] > t[:, None]).mean(axis=1)


def plot_performance_profiles(profiles: Mapping[str, Any], taus: Any, path: str | Path,
                              title: str = "", xlabel: str = "normalised score tau") -> Path:
    """Step plot of each policy's :func:`performance_profile` (PNG, written atomically).

    Args:
        profiles: ``{policy: task scores}``.
        taus: The ``tau`` grid (normalised score).
        path: Output file.
        title: Figure title.
        xlabel: Label of the ``tau`` axis (say what 0 and 1 are).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from maglev_gym.io import atomic_path

    t = np.asarray(taus, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for name, scores in profiles.items():
        ax.step(t, performance_profile(scores, t), where="post",
                label=f"{name} ({len(np.atleast_1d(scores))} tasks)")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of tasks with score > tau")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return path


def scenario_family(scenario: Any) -> str:
    """A split episode's task: ``"<type>-<sensor>"`` of its faults joined by ``"+"``
    (in onset order), or ``"fault-free"``."""
    faults = sorted(getattr(scenario, "faults", ()) or (), key=lambda f: f.get("onset", 0.0))
    if not faults:
        return "fault-free"
    return "+".join(f"{f['type']}-{f['sensor']}" for f in faults)


def _mean_of_means(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(np.stack([np.mean(s, axis=axis) for s in samples], axis=0), axis=0)


def score_summary(figures: Mapping[str, Mapping[str, Sequence[float]]], low: str, high: str,
                  baseline: str | None, rel_tol: float = REL_TOL,
                  n_resamples: int = N_RESAMPLES) -> dict[str, Any]:
    """Normalised scores of every policy on one part, with IQM, CIs and P(improvement).

    Args:
        figures: ``{policy: {task: per-episode figures}}`` (the references included).
        low, high: The references' policy names (scored 0 and 1).
        baseline: Policy the probability of improvement is over (``None``: none).

    Returns:
        ``{"low", "high", "baseline", "tasks": kept, "left_out": {task: reason},
        "policies": {policy: {"iqm", "low", "high" (its CI), "mean": {"estimate",
        "low", "high"} (the plain mean over tasks, which the IQM's trimming can hide a
        few lost tasks from), "tasks", "task_scores", "p_improvement": {"estimate",
        "low", "high"} | None}}}``.

    Raises:
        AggregateError: a reference missing from ``figures``.
    """
    for ref in (low, high):
        if ref not in figures:
            raise AggregateError(f"reference {ref!r} was not scored; scored: {sorted(figures)}")
    out: dict[str, Any] = {"low": low, "high": high, "baseline": baseline, "rel_tol": rel_tol,
                           "policies": {}}
    left: dict[str, str] = {}
    kept_tasks: list[str] | None = None
    for name, fig in figures.items():
        kept, left = normalise(fig, figures[low], figures[high], rel_tol)
        kept_tasks = list(kept)
        entry: dict[str, Any] = {"tasks": len(kept), "task_scores":
                                 {t: float(np.mean(v)) for t, v in kept.items()},
                                 "iqm": None, "low": None, "high": None, "mean": None,
                                 "p_improvement": None}
        if kept:
            est, lo, hi = bootstrap_ci(list(kept.values()), n_resamples=n_resamples)
            mean = bootstrap_ci(list(kept.values()), _mean_of_means, n_resamples=n_resamples)
            entry.update(iqm=est, low=lo, high=hi,
                         mean={"estimate": mean[0], "low": mean[1], "high": mean[2]})
            if baseline is not None and baseline in figures and name != baseline:
                base, _ = normalise(figures[baseline], figures[low], figures[high], rel_tol)
                p = probability_of_improvement([kept[t] for t in kept],
                                               [base[t] for t in kept],
                                               n_resamples=n_resamples)
                entry["p_improvement"] = {"estimate": p[0], "low": p[1], "high": p[2]}
        out["policies"][name] = entry
    out["tasks"] = kept_tasks or []
    out["left_out"] = left
    return out
