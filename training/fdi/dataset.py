"""The classifier dataset in memory, its normalisation and its torch ``Dataset`` views.

:func:`load_arrays` reads one split of a generated dataset
(:mod:`training.fdi.data`) into a :class:`SplitArrays`: the feature matrix
(:func:`training.fdi.features.feature_matrix` and, per episode,
:func:`~training.fdi.features.history_features`), the per-sensor targets and the
episode boundaries. Windows are cut **on the fly** from it, never copied to
disk:

* :class:`LagWindows`: for step ``k``, the features at ``k - lag`` for each lag
  of ``lags`` (clamped at the episode's first sample: causal), and the targets
  at ``k``; the per-step MLP's input;
* :class:`SequenceCrops`: consecutive crops of ``length`` samples of one episode
  (features, targets and a loss mask that is off over the first ``burn_in``
  samples of a crop that does not start at the episode's start, where a
  sequence model starts without its past); the GRU's and TCN's input.

:class:`Normaliser` is fitted on the **training split only** (mean and standard
deviation of each feature over its fault-free samples) and stored with the
model; the val and test splits are transformed with it, never refitted.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.scenarios import check_training_split
from training.fdi.episodes import DataError
from training.fdi.features import (
    FEATURES,
    SENSORS,
    SIGNAL_COLUMNS,
    STEP_FEATURES,
    feature_matrix,
    history_features,
)
from training.fdi.parquet import load_split

__all__ = ["SplitArrays", "Normaliser", "load_arrays", "LagWindows", "SequenceCrops"]

_READ = tuple(c for c in SIGNAL_COLUMNS) + ("episode", "step", "gap_reading",
                                            *(f"fault_label_{s}" for s in SENSORS))


@dataclass
class SplitArrays:
    """One split in memory.

    Attributes:
        split: Split name.
        features: ``(N, len(FEATURES))`` float32, un-normalised.
        labels: ``(N, len(SENSORS))`` int64 targets (0 healthy, else the fault type code).
        readings: ``(N, 3)`` float64 gap, flux, current readings.
        u_prev: ``(N,)`` float64 voltage applied over the last period [V].
        starts: ``(E + 1,)`` row offsets: episode ``e`` is rows ``starts[e]:starts[e+1]``.
        episodes: The per-episode table (a list of dicts, episode order).
    """

    split: str
    features: np.ndarray
    labels: np.ndarray
    readings: np.ndarray
    u_prev: np.ndarray
    starts: np.ndarray
    episodes: list[dict[str, Any]]

    @property
    def n_episodes(self) -> int:
        """Number of episodes."""
        return len(self.starts) - 1

    def episode(self, e: int) -> slice:
        """Rows of episode ``e``."""
        return slice(int(self.starts[e]), int(self.starts[e + 1]))

    def with_noise_reference(self, ref: np.ndarray | None) -> SplitArrays:
        """These episodes with their features through the noise scaling
        (:func:`~training.fdi.features.noise_row`, reference levels ``ref``) before the
        history, as a detector with that reference computes them in the loop; ``None``:
        ``self``."""
        if ref is None:
            return self
        feats = history_features(self.features[:, : len(STEP_FEATURES)], self.starts[:-1],
                                 ref)
        return replace(self, features=feats)

    def padded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(readings (T, E, 3), u_prev (T, E), lengths (E,))``: the episodes side by side
        (for a detector run batched over episodes), each padded with its last sample."""
        E = self.n_episodes
        lens = np.diff(self.starts)
        T = int(lens.max()) if E else 0
        obs = np.zeros((T, E, 3))
        u = np.zeros((T, E))
        for e in range(E):
            sl = self.episode(e)
            n = sl.stop - sl.start
            obs[:n, e] = self.readings[sl]
            obs[n:, e] = self.readings[sl.stop - 1]
            u[:n, e] = self.u_prev[sl]
            u[n:, e] = self.u_prev[sl.stop - 1]
        return obs, u, lens


def load_arrays(root: str | Path, split: str, max_episodes: int | None = None) -> SplitArrays:
    """One split of the dataset under ``root`` (module docstring); ``root`` may list
    several dataset folders separated by commas (e.g. the oracle-flown data and a DAgger
    round), whose episodes are concatenated in that order (``max_episodes`` per folder).

    Raises:
        DataError: missing split, or rows not in episode/step order.
    """
    check_training_split(split, "the classifier's training data (load_arrays)")
    roots = [r for r in str(root).split(",") if r.strip()]
    if len(roots) > 1:
        parts = [load_arrays(r, split, max_episodes) for r in roots]
        offs = np.cumsum([0] + [len(p.labels) for p in parts])
        starts = np.concatenate([p.starts[:-1] + o for p, o in zip(parts, offs, strict=False)]
                                + [offs[-1:]])
        return SplitArrays(split, np.concatenate([p.features for p in parts]),
                           np.concatenate([p.labels for p in parts]),
                           np.concatenate([p.readings for p in parts]),
                           np.concatenate([p.u_prev for p in parts]), starts.astype(np.int64),
                           [e for p in parts for e in p.episodes])
    st, ep = load_split(root, split, columns=_READ)
    eps = ep.to_pylist()
    episode = st.column("episode").to_numpy()
    if episode.size and np.any(np.diff(episode) < 0):
        raise DataError(f"{root}/{split}: rows not in episode order")
    ids = np.array([e["episode"] for e in eps])
    starts = np.searchsorted(episode, ids, side="left")
    starts = np.append(starts, episode.size)
    if max_episodes is not None and max_episodes < len(eps):
        eps = eps[:max_episodes]
        starts = starts[: max_episodes + 1]
    n = int(starts[-1])
    cols = {c: st.column(c).to_numpy()[:n] for c in _READ}
    feats = history_features(feature_matrix(cols), starts[:-1])
    labels = np.stack([cols[f"fault_label_{s}"].astype(np.int64) for s in SENSORS], axis=1)
    readings = np.stack([cols["gap_reading"], cols["flux_reading"], cols["current_reading"]],
                        axis=1).astype(np.float64)
    return SplitArrays(split, feats, labels, readings, cols["u_prev"].astype(np.float64),
                       starts.astype(np.int64), eps)


@dataclass
class Normaliser:
    """Per-feature affine normalisation ``(x - mean) / std``, fitted on training data only."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, arrays: SplitArrays) -> Normaliser:
        """Fit on the fault-free samples of ``arrays`` (must be the training split).

        Raises:
            DataError: ``arrays`` is not the training split, or has no fault-free sample.
        """
        if arrays.split != "train":
            raise DataError(f"the normalisation is fitted on the training split only, "
                            f"not on {arrays.split!r}")
        healthy = (arrays.labels == 0).all(axis=1)
        if not healthy.any():
            raise DataError("no fault-free sample to fit the normalisation on")
        x = arrays.features[healthy].astype(np.float64)
        std = x.std(axis=0)
        return cls(x.mean(axis=0).astype(np.float32),
                   np.where(std > 1e-9, std, 1.0).astype(np.float32))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean) / self.std).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        """JSON form: ``{"features", "mean", "std"}``."""
        return {"features": list(FEATURES), "mean": self.mean.tolist(),
                "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Normaliser:
        """Inverse of :meth:`to_dict`.

        Raises:
            DataError: other features than :data:`FEATURES`.
        """
        if list(d.get("features", [])) != list(FEATURES):
            raise DataError(f"normalisation for features {d.get('features')}, this version "
                            f"computes {list(FEATURES)}")
        return cls(np.asarray(d["mean"], dtype=np.float32),
                   np.asarray(d["std"], dtype=np.float32))


def _torch_dataset():
    from torch.utils.data import Dataset

    return Dataset


class LagWindows(_torch_dataset()):
    """Causal lag windows for step-wise models (module docstring).

    Args:
        arrays: The split.
        norm: The training split's normaliser.
        lags: Non-negative lags [samples], ascending.
        rows: Row indices to serve (default all).
    """

    def __init__(self, arrays: SplitArrays, norm: Normaliser, lags: tuple[int, ...],
                 rows: np.ndarray | None = None) -> None:
        if not lags or min(lags) < 0:
            raise DataError(f"lags = {lags!r} must be non-negative")
        self.x = norm(arrays.features)
        self.y = arrays.labels
        self.lags = np.asarray(lags, dtype=np.int64)
        ep_start = np.repeat(arrays.starts[:-1], np.diff(arrays.starts))
        self.first = ep_start
        self.rows = np.arange(len(self.y)) if rows is None else np.asarray(rows)

    def __len__(self) -> int:
        return len(self.rows)

    def gather(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Batched :meth:`__getitem__`: ``(B, n_lags, F)`` features, ``(B, 3)`` targets."""
        idx = np.maximum(rows[:, None] - self.lags[None, :], self.first[rows][:, None])
        return self.x[idx], self.y[rows]

    def __getitem__(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        x, y = self.gather(self.rows[np.array([i])])
        return x[0], y[0]


class SequenceCrops(_torch_dataset()):
    """Crops of consecutive samples for sequence models (module docstring).

    Args:
        arrays: The split.
        norm: The training split's normaliser.
        length: Crop length [samples].
        burn_in: Loss-masked samples at the start of a crop that starts mid-episode.
        stride: Distance between crop starts (default ``length - burn_in``).
    """

    def __init__(self, arrays: SplitArrays, norm: Normaliser, length: int = 1024,
                 burn_in: int = 256, stride: int | None = None) -> None:
        if not 0 <= burn_in < length:
            raise DataError(f"burn_in = {burn_in!r} must be in [0, length = {length})")
        self.x = norm(arrays.features)
        self.y = arrays.labels
        self.length, self.burn_in = int(length), int(burn_in)
        step = int(stride or (length - burn_in))
        crops = []
        for e in range(arrays.n_episodes):
            a, b = int(arrays.starts[e]), int(arrays.starts[e + 1])
            s = a
            while True:
                crops.append((s, min(s + length, b), s == a))
                if s + length >= b:
                    break
                s += step
        self.crops = crops

    def __len__(self) -> int:
        return len(self.crops)

    def __getitem__(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, b, at_start = self.crops[i]
        n = b - a
        x = np.zeros((self.length, self.x.shape[1]), dtype=np.float32)
        y = np.zeros((self.length, self.y.shape[1]), dtype=np.int64)
        m = np.zeros(self.length, dtype=np.float32)
        x[:n] = self.x[a:b]
        y[:n] = self.y[a:b]
        m[(0 if at_start else self.burn_in):n] = 1.0
        return x, y, m
