"""Episode metrics: the one definition of every figure the project reports.

Pure functions over the arrays of one recorded episode (numpy, SI units). Every
evaluation in the project (``python -m maglev_gym.evaluate``, the leaderboard,
training callbacks, the docs tables) computes its figures here, through
:func:`episode_metrics` on an :class:`~maglev_gym.evaluation.rollout.EpisodeRecord`
(or, step by step without keeping traces, :class:`StreamingMetrics`) and
:func:`aggregate` / :func:`confidence_intervals` over episodes.

**Samples.** An episode of ``T`` control steps is recorded at the ``T + 1``
sample times ``t_k = k dt`` (``k = 0`` is the reset). ``gap`` is the true air
gap ``G`` [m], ``zddot`` the true carriage acceleration [m/s^2], ``current``
the true coil current ``I`` [A], ``voltage`` the applied coil voltage ``u`` [V]
held over the period that ends at ``t_k`` (at ``k = 0`` the steady voltage of
the initial state). ``alarm[k]`` and ``isolated[k]`` are the policy's
diagnosis after it has seen the observation at ``t_k``.

**Definitions** (quoted in docs/baseline.md):

* ``zddot_rms`` [m/s^2]: root mean square of the true carriage acceleration
  ``zddot`` over the samples with ``t >= transient`` (the start-up transient,
  default :data:`TRANSIENT` = 0.5 s, is excluded). On the rough-track
  scenarios this is the paper's stochastic ride-quality figure.
* ``i_rms`` [A]: RMS of the current deviation ``I - I_eq`` over
  ``t >= transient``, where ``I_eq`` is the equilibrium current of the
  episode's plant at the nominal gap (``EMSParams.I_eq``; ``I_o`` = 10 A for
  the nominal plant).
* ``gap_rms`` [m]: RMS of the gap deviation ``G - G_o`` over ``t >= transient``.
* ``gap_peak`` [m]: maximum of ``|G - G_o|`` over the whole episode.
* ``u_peak`` [V]: maximum of ``|u - u_o|`` of the applied voltage over the
  whole episode, ``u_o = R I_o`` (100 V nominal; the centre of the action
  range).
* ``settling_time`` [s]: deterministic (gradient) response only. With
  ``band = max(settle_frac * gap_peak, settle_floor)`` (defaults 2 % and
  :data:`SETTLE_FLOOR` = 1 mm), the time from the start of the gradient
  transition (the track's ``start_time``) until ``|G - G_o|`` enters the band
  for the last time: ``t_{j+1} - start_time`` where ``j`` is the last sample
  with ``|G - G_o| > band`` (0 if ``|G - G_o|`` never leaves the band after
  the start). ``inf`` when the last sample is still outside the band (not
  settled within the episode, e.g. the suspension was lost); ``NaN`` when
  the track has no gradient or has roughness as well (track mode ``both``:
  a rough-track response never settles into a band). The band rule and the start are those of the
  linear analysis (:mod:`baselines.analysis`), which has no floor:
  ``settle_floor=0`` on a noise-free response gives its figure. The floor is
  there because sensor noise alone makes the true gap wander (paper
  controller, no track input: std 0.17 mm, peaks up to 0.77 mm in 5 s over
  20 seeds), far more than 2 % of a 7 mm peak; without it the figure would
  measure the last noise excursion, not the end of the transient.
* ``survived`` (bool): the episode reached its time limit without
  termination (no contact, no loss of lift, no non-finite state).
* ``detection_delay`` [s]: ``t_k - onset`` for the first sample ``k`` at which
  the alarm *rises* (``alarm[k]`` true, ``alarm[k-1]`` false) with
  ``t_k >= onset``, where ``onset`` is the earliest fault onset of the
  scenario. An alarm raised before the onset and still on is a false alarm,
  not a detection (never a zero delay). ``NaN`` when the alarm never sounds at or after the
  onset (missed), when the scenario has no fault, when the fault would start
  after the episode ended, or when the policy has no diagnoser.
* ``false_alarms`` (int): number of rising edges of ``alarm`` (samples with
  ``alarm[k]`` true and ``alarm[k-1]`` false, ``alarm[-1]`` taken as false) at
  ``t_k < onset``, i.e. before the fault (over the whole episode when there is
  no fault in it). ``None`` when the policy has no diagnoser (the figure does
  not exist; tables print ``-``).
* ``isolation_correct`` (bool or ``None``): whether the set of sensors
  isolated at the end of the episode equals the set of faulty sensors. The
  isolated set is read from ``isolated_mask[-1]`` (per-sensor flags, for a
  diagnoser that isolates several sensors) when the record has one, else from
  ``isolated[-1]`` (an index into the observation's sensors, ``-1`` for none:
  the empty set). The faulty set holds the sensors of the faults whose onset
  lies within the episode (``fault_sensor_onsets``; without it, every sensor of
  ``fault_sensors`` once the earliest onset is in the episode). So with a
  fault in the episode, isolating one of two faulty sensors is *not* correct
  (a single-sensor diagnoser can never be right on a two-sensor fault); without
  one, nothing may be isolated. ``None`` when the policy has no diagnoser.

The RMS window must exist: a ``transient`` given explicitly that is longer
than an episode that ran its full length (truncated, not terminated) raises
:class:`MetricsError` naming both. An episode ended early by termination may
end before the window, and so may a short episode under the default transient
(``transient=None``, :data:`TRANSIENT`): their RMS figures are ``NaN``.
* ``duration`` [s]: time of the last sample (the episode's length).
* ``episode_return`` [-]: the sum of the env's rewards over the episode's steps
  (:mod:`maglev_gym.reward`: each alive step pays in (0, 1], so an episode that is
  lost early returns less); ``NaN`` for a record without rewards.

**Not reached.** An episode *lost before its fault's onset* (terminated, with the
scenario's earliest onset after its last sample) never reached the window the fault
figures describe: its ``detection_delay`` is ``NaN`` and its ``false_alarms`` and
``isolation_correct`` are ``None`` (tables print ``-``), never ``0`` or ``True``; they
leave the aggregates' denominators. Likewise an episode lost before its gradient
transition starts has ``settling_time`` ``NaN`` (there was no response to settle), and
an episode that ends before the RMS window has ``NaN`` RMS figures. An episode that ran
its full length with the onset after its end is a fault-free episode (its window is the
whole episode).

:func:`aggregate` averages these over seeds and says how many episodes stand behind
each mean (see there).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from maglev_gym.errors import MaglevGymError

__all__ = [
    "MetricsError",
    "TRANSIENT",
    "SETTLE_FRAC",
    "SETTLE_FLOOR",
    "METRIC_KEYS",
    "METRIC_UNITS",
    "RecordLike",
    "rms",
    "window_rms",
    "zddot_rms",
    "i_rms",
    "gap_rms",
    "gap_peak",
    "u_peak",
    "settling_time",
    "settling_instants",
    "detection_delay",
    "false_alarms",
    "isolation_correct",
    "isolated_set",
    "faulty_set",
    "lost_before",
    "check_window",
    "episode_metrics",
    "aggregate",
    "confidence_intervals",
    "StreamingMetrics",
]

TRANSIENT: float = 0.5
"""Default start-up transient [s] excluded from the RMS figures."""

SETTLE_FRAC: float = 0.02
"""Default settling band as a fraction of the peak gap deviation (2 %)."""

SETTLE_FLOOR: float = 1e-3
"""Default absolute floor of the settling band [m] (1 mm; above the noise-driven gap wander)."""

METRIC_UNITS: dict[str, str] = {
    "zddot_rms": "m/s^2",
    "i_rms": "A",
    "gap_rms": "m",
    "gap_peak": "m",
    "u_peak": "V",
    "settling_time": "s",
    "survived": "-",
    "detection_delay": "s",
    "false_alarms": "-",
    "isolation_correct": "-",
    "duration": "s",
    "episode_return": "-",
}
"""SI unit of every metric of :func:`episode_metrics`, in table order."""

METRIC_KEYS: tuple[str, ...] = tuple(METRIC_UNITS)
"""Keys of :func:`episode_metrics`, in table order."""


class MetricsError(MaglevGymError, ValueError):
    """Arrays of an episode have the wrong shape, or a bad metric argument."""


class RecordLike(Protocol):
    """What :func:`episode_metrics` reads from a record.

    (:class:`~maglev_gym.evaluation.rollout.EpisodeRecord` is one.)

    Arrays have one entry per sample (``T + 1``); ``alarm`` / ``isolated`` are
    ``None`` without a diagnoser.
    """

    t: np.ndarray
    gap: np.ndarray
    zddot: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    alarm: np.ndarray | None
    isolated: np.ndarray | None
    # optional: ``isolated_mask`` (n, n_sensors) bool, ``fault_sensor_onsets``
    # (earliest onset per entry of ``fault_sensors``), read with getattr
    G_o: float
    I_eq: float
    u_o: float
    gradient_start: float | None
    fault_onset: float
    fault_sensors: tuple[int, ...]
    truncated: bool
    terminated: bool


# ------------------------------------------------------------------ helpers
def _vec(name: str, x: Any) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise MetricsError(f"{name} must be a 1-D array, got shape {a.shape}")
    return a


def _same_length(t: np.ndarray, **arrays: np.ndarray) -> None:
    for name, a in arrays.items():
        if a.shape != t.shape:
            raise MetricsError(f"{name} has shape {a.shape}; expected {t.shape} like t")


def _check_transient(transient: float) -> None:
    if isinstance(transient, bool) or not isinstance(transient, (int, float, np.floating)) or \
            not (math.isfinite(transient) and transient >= 0):
        raise MetricsError(f"transient = {transient!r} s must be a finite number >= 0")


def rms(x: Any) -> float:
    """Root mean square of ``x`` (``NaN`` for an empty array)."""
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size == 0:
        return math.nan
    return float(np.sqrt(np.mean(a * a)))


def window_rms(t: Any, x: Any, transient: float = TRANSIENT) -> float:
    """RMS of ``x`` over the samples with ``t >= transient`` (``NaN`` if there are none).

    Raises:
        MetricsError: ``t`` and ``x`` differ in shape, or a bad ``transient``.
    """
    _check_transient(transient)
    t = _vec("t", t)
    x = _vec("x", x)
    _same_length(t, x=x)
    return rms(x[t >= transient])


# ------------------------------------------------------------ ride figures
def zddot_rms(t: Any, zddot: Any, transient: float = TRANSIENT) -> float:
    """RMS true carriage acceleration [m/s^2] after the transient (module docstring)."""
    return window_rms(t, zddot, transient)


def i_rms(t: Any, current: Any, I_eq: float, transient: float = TRANSIENT) -> float:
    """RMS of ``I - I_eq`` [A] after the transient (module docstring)."""
    return window_rms(t, _vec("current", current) - float(I_eq), transient)


def gap_rms(t: Any, gap: Any, G_o: float, transient: float = TRANSIENT) -> float:
    """RMS of ``G - G_o`` [m] after the transient (module docstring)."""
    return window_rms(t, _vec("gap", gap) - float(G_o), transient)


def gap_peak(gap: Any, G_o: float) -> float:
    """Peak ``|G - G_o|`` [m] over the episode (``NaN`` if empty)."""
    g = _vec("gap", gap)
    return float(np.max(np.abs(g - float(G_o)))) if g.size else math.nan


def u_peak(voltage: Any, u_o: float) -> float:
    """Peak ``|u - u_o|`` [V] of the applied voltage over the episode (``NaN`` if empty)."""
    u = _vec("voltage", voltage)
    return float(np.max(np.abs(u - float(u_o)))) if u.size else math.nan


def settling_time(
    t: Any,
    gap_dev: Any,
    start_time: float | None,
    settle_frac: float = SETTLE_FRAC,
    settle_floor: float = SETTLE_FLOOR,
) -> float:
    """Settling time [s] of the gap deviation, from the start of the gradient transition.

    Args:
        t: Sample times [s], increasing, shape ``(n,)``.
        gap_dev: Gap deviation ``G - G_o`` [m], shape ``(n,)``.
        start_time: Start of the gradient transition [s]; ``None`` when the
            track has no gradient (or is also rough).
        settle_frac: Band as a fraction of the peak ``|gap_dev|`` (in (0, 1)).
        settle_floor: Absolute lower bound of the band [m] (>= 0; 0 gives the
            pure fractional band of :mod:`baselines.analysis`).

    Returns:
        ``t[j + 1] - start_time`` with ``j`` the last sample where
        ``|gap_dev| > max(settle_frac * peak, settle_floor)`` (``0`` if that is
        before the start or there is none); ``inf`` if the last sample is
        outside the band or the peak is not finite; ``NaN`` if ``start_time``
        is ``None`` or there are no samples.

    Raises:
        MetricsError: bad shapes or arguments.
    """
    if not 0.0 < settle_frac < 1.0:
        raise MetricsError(f"settle_frac = {settle_frac!r} must be in (0, 1)")
    if not (math.isfinite(settle_floor) and settle_floor >= 0):
        raise MetricsError(f"settle_floor = {settle_floor!r} m must be finite and >= 0")
    t = _vec("t", t)
    g = _vec("gap_dev", gap_dev)
    _same_length(t, gap_dev=g)
    if start_time is None or t.size == 0:
        return math.nan
    inst = float(settling_instants(t, np.abs(g)[None, :], settle_frac, settle_floor)[0])
    return max(inst - float(start_time), 0.0)


def settling_instants(t: np.ndarray, abs_dev: np.ndarray, settle_frac: float = SETTLE_FRAC,
                      settle_floor: float = SETTLE_FLOOR) -> np.ndarray:
    """The settling rule, batched: per row, when ``abs_dev`` enters its band for good.

    ``band = max(settle_frac * peak, settle_floor)`` with ``peak`` the row's
    maximum; the result is ``t[j + 1]`` for ``j`` the last sample with
    ``abs_dev > band`` (a NaN counts as outside), ``-inf`` if there is none
    (inside from the start), ``inf`` if ``j`` is the last sample or the peak is
    not finite (never settled). :func:`settling_time` and the linear analysis
    (``baselines.analysis``, ``settle_floor = 0``) both measure from it.

    Args:
        t: Sample times ``(n,)``.
        abs_dev: ``|G - G_o|`` per row, ``(P, n)``.
    """
    ag = np.asarray(abs_dev, dtype=np.float64)
    peak = ag.max(axis=1)
    band = np.maximum(settle_frac * peak, settle_floor)
    outside = ~(ag <= band[:, None])
    has = outside.any(axis=1)
    last = t.size - 1 - outside[:, ::-1].argmax(axis=1)
    inst = np.where(has, t[np.minimum(last + 1, t.size - 1)], -np.inf)
    return np.where((has & (last >= t.size - 1)) | ~np.isfinite(peak), np.inf, inst)


# ------------------------------------------------------------ fault figures
def _alarm_vec(alarm: Any, t: np.ndarray) -> np.ndarray:
    a = np.asarray(alarm).reshape(-1).astype(bool)
    if a.shape != t.shape:
        raise MetricsError(f"alarm has shape {a.shape}; expected {t.shape} like t")
    return a


def _fault_in_episode(t: np.ndarray, onset: float) -> bool:
    return t.size > 0 and math.isfinite(onset) and onset <= float(t[-1])


def detection_delay(t: Any, alarm: Any, onset: float) -> float:
    """Detection delay [s]: first alarm at or after ``onset`` minus ``onset`` (module docstring).

    Args:
        t: Sample times [s].
        alarm: Per-sample alarm flags (bool), same shape as ``t``.
        onset: Fault onset [s] (``inf`` for no fault).

    Returns:
        The delay from the first alarm that *rises* at or after the onset, or
        ``NaN`` if no fault is in the episode or it is missed. An alarm raised
        before the onset and still on is a false alarm, not a detection: it
        never gives a zero delay.
    """
    t = _vec("t", t)
    a = _alarm_vec(alarm, t)
    if not _fault_in_episode(t, onset):
        return math.nan
    rising = a & ~np.concatenate(([False], a[:-1]))
    hit = np.flatnonzero(rising & (t >= onset))
    return float(t[hit[0]] - onset) if hit.size else math.nan


def false_alarms(t: Any, alarm: Any, onset: float = math.inf) -> int:
    """Rising edges of ``alarm`` at ``t < onset`` (the whole episode for ``onset = inf``)."""
    t = _vec("t", t)
    a = _alarm_vec(alarm, t)
    rising = a & ~np.concatenate(([False], a[:-1]))
    return int(np.count_nonzero(rising & (t < onset)))


def isolated_set(isolated: Any = None, isolated_mask: Any = None) -> frozenset[int]:
    """The set of sensors isolated at the last sample.

    ``isolated_mask`` (``(n, n_sensors)`` bool, or one row ``(n_sensors,)``) wins
    when given; else ``isolated`` (``(n,)`` int, ``-1`` none, or one int).

    Raises:
        MetricsError: both ``None``, or an empty array.
    """
    if isolated_mask is not None:
        m = np.asarray(isolated_mask, dtype=bool)
        if m.size == 0:
            raise MetricsError("isolated_mask is empty")
        last_row = m.reshape(-1) if m.ndim <= 1 else m.reshape(-1, m.shape[-1])[-1]
        return frozenset(int(j) for j in np.flatnonzero(last_row))
    if isolated is None:
        raise MetricsError("isolated_set() needs isolated or isolated_mask")
    iso = np.asarray(isolated).reshape(-1)
    if iso.size == 0:
        raise MetricsError("isolated is empty")
    last = int(iso[-1])
    return frozenset() if last < 0 else frozenset((last,))


def faulty_set(fault_sensors: Sequence[int], t_end: float, onset: float,
               sensor_onsets: Sequence[float] | None = None) -> frozenset[int]:
    """The sensors whose fault starts within an episode ending at ``t_end``.

    Args:
        fault_sensors: Indices of the scenario's faulty sensors.
        t_end: Time of the episode's last sample [s].
        onset: Earliest fault onset [s] (``inf``: none).
        sensor_onsets: Earliest onset per entry of ``fault_sensors``; ``None``:
            all of them once ``onset`` is within the episode.
    """
    if not (math.isfinite(onset) and onset <= t_end):
        return frozenset()
    if sensor_onsets is None:
        return frozenset(int(s) for s in fault_sensors)
    return frozenset(int(s) for s, o in zip(fault_sensors, sensor_onsets, strict=True)
                     if float(o) <= t_end)


def isolation_correct(
    isolated: Any, fault_sensors: Sequence[int], fault_in_episode: bool,
    isolated_mask: Any = None,
) -> bool:
    """Whether the final isolation is right (module docstring): the isolated set
    equals the faulty set.

    Args:
        isolated: Per-sample isolated sensor index (``-1`` for none), or ``None``
            with ``isolated_mask``.
        fault_sensors: Indices of the faulty sensors (of the faults in the episode).
        fault_in_episode: Whether a fault started within the episode.
        isolated_mask: Per-sample per-sensor isolation flags ``(n, n_sensors)``
            (wins over ``isolated``), or ``None``.
    """
    got = isolated_set(isolated, isolated_mask)
    want = frozenset(int(s) for s in fault_sensors) if fault_in_episode else frozenset()
    return got == want


def lost_before(when: float | None, t_end: float, terminated: bool) -> bool:
    """Whether an episode ended by termination at ``t_end`` was lost before ``when``
    (a fault's onset, a gradient's start; ``None`` or ``inf``: never), i.e. never reached
    the window a figure about ``when`` describes (module docstring, "Not reached")."""
    return (bool(terminated) and when is not None and math.isfinite(float(when))
            and float(when) > t_end)


def check_window(transient: float, t_end: float, ran_full_length: bool) -> None:
    """Reject a transient that leaves no RMS window in a full-length episode.

    Raises:
        MetricsError: ``ran_full_length`` and ``transient > t_end`` (the message
            names the transient and the episode length).
    """
    if ran_full_length and transient > t_end:
        raise MetricsError(f"transient = {transient!r} s is longer than the episode "
                           f"({t_end!r} s): no sample is left for the RMS figures; "
                           f"allowed: 0 <= transient <= {t_end!r} s")


# ------------------------------------------------------------------ episode
def episode_metrics(
    record: RecordLike,
    transient: float | None = None,
    settle_frac: float = SETTLE_FRAC,
    settle_floor: float = SETTLE_FLOOR,
) -> dict[str, Any]:
    """All metrics of one recorded episode (definitions in the module docstring).

    Args:
        record: A :class:`~maglev_gym.evaluation.rollout.EpisodeRecord` (see :class:`RecordLike`).
        transient: Start-up transient [s] excluded from the RMS figures;
            ``None``: :data:`TRANSIENT`. A given transient longer than an
            episode that ran its full length raises; the default does not (a
            short episode then has ``NaN`` RMS figures).
        settle_frac: Settling band fraction of the peak.
        settle_floor: Settling band floor [m].

    Raises:
        MetricsError: bad shapes or arguments, or a given ``transient`` beyond
            the end of a full-length episode (the message names both).

    Returns:
        Dict with exactly the keys :data:`METRIC_KEYS`: floats, ``survived``
        bool, ``false_alarms`` int or ``None``, ``isolation_correct`` bool or ``None``
        (``None``: no diagnoser, or not reached).
    """
    t = _vec("t", record.t)
    gap = _vec("gap", record.gap)
    zdd = _vec("zddot", record.zddot)
    cur = _vec("current", record.current)
    volt = _vec("voltage", record.voltage)
    _same_length(t, gap=gap, zddot=zdd, current=cur, voltage=volt)
    strict = transient is not None
    transient = TRANSIENT if transient is None else transient
    _check_transient(transient)
    onset = float(record.fault_onset)
    in_ep = _fault_in_episode(t, onset)
    if strict and t.size:
        check_window(float(transient), float(t[-1]),
                     bool(record.truncated and not record.terminated))
    t_end = float(t[-1]) if t.size else -math.inf
    unreached = lost_before(onset, t_end, record.terminated)
    if record.alarm is None or unreached:  # no detector / not reached: "-", never 0
        delay, n_false = math.nan, None
    else:
        delay = detection_delay(t, record.alarm, onset)
        n_false = false_alarms(t, record.alarm, onset if in_ep else math.inf)
    mask = getattr(record, "isolated_mask", None)
    if (record.isolated is None and mask is None) or unreached:
        iso = None
    else:
        want = faulty_set(record.fault_sensors, t_end, onset,
                          getattr(record, "fault_sensor_onsets", None))
        iso = isolated_set(record.isolated, mask) == want
    settle = (math.nan if lost_before(record.gradient_start, t_end, record.terminated) else
              settling_time(t, gap - float(record.G_o), record.gradient_start, settle_frac,
                            settle_floor))
    return {
        "zddot_rms": zddot_rms(t, zdd, transient),
        "i_rms": i_rms(t, cur, record.I_eq, transient),
        "gap_rms": gap_rms(t, gap, record.G_o, transient),
        "gap_peak": gap_peak(gap, record.G_o),
        "u_peak": u_peak(volt, record.u_o),
        "settling_time": settle,
        "survived": bool(record.truncated and not record.terminated),
        "detection_delay": delay,
        "false_alarms": n_false,
        "isolation_correct": iso,
        "duration": float(t[-1]) if t.size else 0.0,
        "episode_return": _episode_return(getattr(record, "reward", None), t),
    }


def _episode_return(reward: Any, t: np.ndarray) -> float:
    if reward is None:
        return math.nan
    r = _vec("reward", reward)
    _same_length(t, reward=r)
    return float(np.sum(r))


def aggregate(per_seed: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Means over seeds of :func:`episode_metrics` dicts.

    * bool metrics (``survived``, ``isolation_correct``): the fraction of
      seeds where true; ``None`` values (no diagnoser) are left out, and the
      result is ``None`` when every value is ``None``;
    * numbers: the mean over the seeds where the value is not NaN
      (``nanmean``: a missed detection does not enter the mean detection
      delay; ``inf`` propagates), ``NaN`` when every value is NaN;
    * ``n_seeds``: the number of dicts;
    * ``n_per_figure``: per aggregated key, the number of episodes behind its figure (the
      denominator: the values that are neither ``None`` nor NaN). Where it is below
      ``n_seeds`` tables print ``mean (n)``.

    Keys are those of the first dict (other keys, e.g. ``seed``, are skipped
    when not numeric).

    Raises:
        MetricsError: empty input or dicts with different keys.
    """
    rows = list(per_seed)
    if not rows:
        raise MetricsError("aggregate() needs at least one metrics dict")
    keys = list(rows[0])
    for r in rows[1:]:
        if set(r) != set(keys):
            raise MetricsError(f"metric dicts differ in keys: {sorted(r)} vs {sorted(keys)}")
    out: dict[str, Any] = {}
    counts: dict[str, int] = {}
    for k in keys:
        vals = [r[k] for r in rows]
        present = [v for v in vals if v is not None]
        if not present:
            out[k], counts[k] = None, 0
        elif all(isinstance(v, (bool, np.bool_)) for v in present):
            out[k] = float(np.mean(np.asarray(present, dtype=float)))
            counts[k] = len(present)
        elif all(isinstance(v, (int, float, np.integer, np.floating)) for v in present):
            arr = np.asarray(present, dtype=float)
            finite_or_inf = arr[~np.isnan(arr)]
            out[k] = float(np.mean(finite_or_inf)) if finite_or_inf.size else math.nan
            counts[k] = int(finite_or_inf.size)
        # non-numeric entries (names) are not aggregated
    out["n_seeds"] = len(rows)
    out["n_per_figure"] = counts
    return out


def _t95(n: int) -> float:
    """Two-sided 95 % Student-t quantile for ``n - 1`` degrees of freedom."""
    from scipy.stats import t as student_t

    return float(student_t.ppf(0.975, n - 1))


def _wilson(k: float, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a fraction ``k / n``."""
    z = 1.959963984540054
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def confidence_intervals(per_seed: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """95 % confidence intervals across episodes of :func:`episode_metrics` dicts.

    For every key :func:`aggregate` averages: ``{"mean", "low", "high", "n"}``
    with ``n`` the episodes that enter the figure. Fractions (bool metrics):
    Wilson score interval. Numbers: Student-t interval of the mean over the
    non-NaN values (``low == high == mean`` for one value; NaN where there is
    none; an ``inf`` value makes the interval ``inf``). ``None`` where the
    metric does not exist (every value ``None``).
    """
    rows = list(per_seed)
    agg = aggregate(rows)
    out: dict[str, Any] = {}
    for k in agg:
        if k in ("n_seeds", "n_per_figure"):
            continue
        present = [r[k] for r in rows if r.get(k) is not None]
        if agg[k] is None or not present:
            out[k] = None
            continue
        if all(isinstance(v, (bool, np.bool_)) for v in present):
            n = len(present)
            lo, hi = _wilson(float(sum(bool(v) for v in present)), n)
        else:
            arr = np.asarray(present, dtype=float)
            arr = arr[~np.isnan(arr)]
            n = int(arr.size)
            if n == 0:
                lo = hi = math.nan
            elif not np.isfinite(arr).all():
                lo = hi = math.inf
            elif n == 1:
                lo = hi = float(arr[0])
            else:
                half = _t95(n) * float(np.std(arr, ddof=1)) / math.sqrt(n)
                lo, hi = float(arr.mean()) - half, float(arr.mean()) + half
        out[k] = {"mean": agg[k], "low": lo, "high": hi, "n": n}
    return out


# ------------------------------------------------------------ streaming
class StreamingMetrics:
    """:func:`episode_metrics` of ``n`` episodes accumulated sample by sample.

    The same definitions (module docstring) with ``O(n)`` memory, whatever the
    episode length: running sums of squares after the transient, running peaks,
    and for the settling time the last sample outside the band of the running
    peak. That last one is exact: the band ``max(frac * peak, floor)`` only
    grows when the peak does, and the sample that raises the peak above the
    floor lies outside its own band, so no earlier exceedance can matter
    afterwards. RMS values equal :func:`episode_metrics`' up to the order of
    floating-point summation (relative 1e-12).

    Args:
        meta: Per episode, the record fields the figures need: ``G_o``,
            ``I_eq``, ``u_o``, ``gradient_start``, ``fault_onset``,
            ``fault_sensors``.
        diagnoser: Whether alarms and isolations are given to :meth:`add`.
        transient, settle_frac, settle_floor: As :func:`episode_metrics`.
    """

    def __init__(self, meta: Sequence[Mapping[str, Any]], diagnoser: bool,
                 transient: float | None = None, settle_frac: float = SETTLE_FRAC,
                 settle_floor: float = SETTLE_FLOOR) -> None:
        self.strict = transient is not None
        transient = TRANSIENT if transient is None else transient
        _check_transient(transient)
        if not 0.0 < settle_frac < 1.0:
            raise MetricsError(f"settle_frac = {settle_frac!r} must be in (0, 1)")
        n = len(meta)
        self.diag = diagnoser
        self.transient = float(transient)
        self.frac, self.floor = float(settle_frac), float(settle_floor)

        def col(k: str) -> np.ndarray:
            return np.array([math.nan if m[k] is None else float(m[k]) for m in meta])

        self.G_o, self.I_eq, self.u_o = col("G_o"), col("I_eq"), col("u_o")
        self.onset, self.start = col("fault_onset"), col("gradient_start")
        self.fault_sensors = [tuple(int(s) for s in m["fault_sensors"]) for m in meta]
        self.sensor_onsets = [m.get("fault_sensor_onsets") for m in meta]
        self.sq = {k: np.zeros(n) for k in ("zddot", "current", "gap")}
        self.count = np.zeros(n, dtype=np.int64)
        self.samples = np.zeros(n, dtype=np.int64)
        self.t_last = np.zeros(n)
        self.gap_peak = np.full(n, -np.inf)  # NaN-propagating, like np.max
        self.u_peak = np.full(n, -np.inf)
        self.outside = np.zeros(n, dtype=bool)  # the latest sample is outside its band
        self.any_out = np.zeros(n, dtype=bool)
        self.settle_t = np.full(n, np.nan)  # t of the sample after the last one outside
        self.prev_alarm = np.zeros(n, dtype=bool)
        self.delay = np.full(n, np.nan)
        self.false_alarms = np.zeros(n, dtype=np.int64)
        self.isolated = np.full(n, -1, dtype=np.int64)
        self.isolated_mask: np.ndarray | None = None  # (n, n_sensors) once a mask is given
        self.ret = np.zeros(n)
        self.has_reward = False

    def add(self, valid: np.ndarray, t: np.ndarray, gap: np.ndarray, zddot: np.ndarray,
            current: np.ndarray, voltage: np.ndarray, alarm: np.ndarray | None = None,
            isolated: np.ndarray | None = None,
            isolated_mask: np.ndarray | None = None, reward: np.ndarray | None = None
            ) -> None:
        """Add one sample of every episode where ``valid`` (arrays ``(n,)``;
        ``isolated_mask`` ``(n, n_sensors)`` bool, optional; ``reward`` ``(n,)``: the
        reward of the step that ended at this sample, optional: without it the
        ``episode_return`` is NaN)."""
        v = np.asarray(valid, dtype=bool)
        if reward is not None:
            self.has_reward = True
            self.ret[v] += np.asarray(reward, dtype=np.float64).reshape(len(v))[v]
        t = np.asarray(t, dtype=np.float64)
        dev = np.asarray(gap, dtype=np.float64) - self.G_o
        win = v & (t >= self.transient)
        self.sq["zddot"][win] += np.square(np.asarray(zddot, dtype=np.float64)[win])
        self.sq["current"][win] += np.square(np.asarray(current, dtype=np.float64)[win]
                                             - self.I_eq[win])
        self.sq["gap"][win] += np.square(dev[win])
        self.count[win] += 1
        a = np.abs(dev)
        # the previous sample was the last one outside so far: this one ends it
        ends = v & self.outside
        self.settle_t[ends] = t[ends]
        self.gap_peak[v] = np.maximum(self.gap_peak[v], a[v])
        with np.errstate(invalid="ignore"):
            out = ~(a <= np.maximum(self.frac * self.gap_peak, self.floor))
        self.outside[v] = out[v]
        self.any_out |= v & out
        u = np.abs(np.asarray(voltage, dtype=np.float64) - self.u_o)
        self.u_peak[v] = np.maximum(self.u_peak[v], u[v])
        self.t_last[v] = t[v]
        self.samples[v] += 1
        if self.diag:
            al = np.asarray(alarm, dtype=bool)
            rising = v & al & ~self.prev_alarm
            first = rising & (t >= self.onset) & np.isnan(self.delay)
            self.delay[first] = t[first] - self.onset[first]
            self.false_alarms[rising & (t < self.onset)] += 1
            self.prev_alarm[v] = al[v]
            if isolated is not None:
                self.isolated[v] = np.asarray(isolated, dtype=np.int64)[v]
            if isolated_mask is not None:
                m = np.asarray(isolated_mask, dtype=bool).reshape(len(v), -1)
                if self.isolated_mask is None:
                    self.isolated_mask = np.zeros(m.shape, dtype=bool)
                self.isolated_mask[v] = m[v]

    def result(self, i: int, terminated: bool, truncated: bool) -> dict[str, Any]:
        """The metrics dict of episode ``i`` (keys :data:`METRIC_KEYS`)."""
        def wrms(k: str) -> float:
            return math.sqrt(self.sq[k][i] / self.count[i]) if self.count[i] else math.nan

        n_s = int(self.samples[i])
        if self.strict and n_s:
            check_window(self.transient, float(self.t_last[i]), bool(truncated and not terminated))
        onset = float(self.onset[i])
        in_ep = n_s > 0 and math.isfinite(onset) and onset <= float(self.t_last[i])
        peak = float(self.gap_peak[i]) if n_s else math.nan
        t_end = float(self.t_last[i]) if n_s else -math.inf
        start = None if math.isnan(self.start[i]) else float(self.start[i])
        if start is None or n_s == 0 or lost_before(start, t_end, terminated):
            settle = math.nan
        elif not math.isfinite(peak) or self.outside[i]:
            settle = math.inf
        elif not self.any_out[i]:
            settle = 0.0
        else:
            settle = max(float(self.settle_t[i]) - float(self.start[i]), 0.0)
        if self.diag and lost_before(onset, t_end, terminated):
            delay, n_false, iso = math.nan, None, None  # not reached
        elif self.diag:
            delay = float(self.delay[i]) if in_ep else math.nan
            n_false = int(self.false_alarms[i])
            want = faulty_set(self.fault_sensors[i], float(self.t_last[i]) if n_s else -math.inf,
                              onset, self.sensor_onsets[i])
            got = (isolated_set(isolated_mask=self.isolated_mask[i])
                   if self.isolated_mask is not None else isolated_set(self.isolated[i]))
            iso: bool | None = got == want
        else:
            delay, n_false, iso = math.nan, None, None
        return {
            "zddot_rms": wrms("zddot"), "i_rms": wrms("current"), "gap_rms": wrms("gap"),
            "gap_peak": peak, "u_peak": float(self.u_peak[i]) if n_s else math.nan,
            "settling_time": settle,
            "survived": bool(truncated and not terminated),
            "detection_delay": delay, "false_alarms": n_false, "isolation_correct": iso,
            "duration": float(self.t_last[i]) if n_s else 0.0,
            "episode_return": float(self.ret[i]) if self.has_reward else math.nan,
        }
