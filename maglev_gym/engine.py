"""Batch engine: the state of ``n`` simulated quarter-cars and their per-step glue.

Both :class:`~maglev_gym.env.MaglevEMSEnv` (``n = 1``) and
:class:`~maglev_gym.vector_env.MaglevEMSVectorEnv` run on this class, so a
vector env row and a single env given the same seed and actions produce the
same trajectory bit for bit.

Random numbers. Each row has its own ``numpy.random.Generator`` (the env's
``np_random``). The row's track roughness and sensor noise come from one
continuous stream of standard normals drawn from that generator in blocks of
``block x w``, one column per channel in use (roughness on a rough track, then
gap, flux, current and accelerometer noise where their std is not zero); a
new block is drawn when one is used up, when the row gets a new generator (a
reset with a seed) and when a reset changes the channels in use. A reset
without a seed otherwise continues the stream, as the generator itself
continues. At every reset the row also draws one integer that seeds the
generator of its faults. So a row's randomness depends only on its own
generator and on how many steps and resets it has run.

Layout: a structure of arrays (one column per env), see
:mod:`maglev_gym.functional`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_gym.config import EpisodeConfig
from maglev_gym.faults import FaultSet, make_faults
from maglev_gym.functional import N_NOISE, TERMINATION_REASONS, batch_step, observe_rows
from maglev_gym.params import PARAM_FIELDS
from maglev_gym.reward import RewardSpec
from maglev_gym.track import roughness_std

__all__ = ["BatchEngine"]


@njit(cache=True)
def _clip_rows(y, lo, hi, out):
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            v = y[i, j]
            if v < lo[j]:
                v = lo[j]
            elif v > hi[j]:
                v = hi[j]
            out[i, j] = v
    return out


class _ConfigArrays:
    """The columns a configuration writes into the engine, computed once per config."""

    __slots__ = ("cfg", "P", "T", "sens_std", "x0", "u_hold", "saturating", "channels", "width")

    def __init__(self, cfg: EpisodeConfig, dt: float) -> None:
        p = cfg.params
        tr = cfg.track
        s = cfg.sensors
        self.cfg = cfg  # keep alive: the cache is keyed by id()
        self.P = p.as_array()
        self.T = np.array([1.0 if tr.deterministic else 0.0, roughness_std(tr, dt),
                           tr.final_velocity, tr.accel_limit, tr.jerk_limit, tr.start_time])
        self.sens_std = np.array([s.gap_noise, s.flux_noise, s.current_noise, s.accel_noise])
        self.x0 = cfg.initial_vector()
        self.u_hold = p.R_eff * self.x0[0]  # the voltage that holds the initial current
        self.saturating = bool(np.isfinite(p.B_sat))
        used = [self.T[1] > 0, s.gap_noise > 0, s.flux_noise > 0, s.current_noise > 0,
                s.accelerometer and s.accel_noise > 0]
        self.channels = np.cumsum(used) - 1
        self.channels[~np.array(used)] = -1
        self.width = int(sum(used))


class BatchEngine:
    """Arrays and per-row objects of ``n`` environments.

    Args:
        n: Number of rows.
        dt: Control period [s].
        n_substeps: RK4 substeps per period.
        u_span: Volts per unit action.
        reward: Reward and termination settings.
        sensor_low, sensor_high: Measuring ranges of the observed sensors (the
            observation space), shape (n_sensors,).
        block: Steps of random numbers drawn at a time per row.
    """

    def __init__(self, n: int, dt: float, n_substeps: int, u_span: float, reward: RewardSpec,
                 sensor_low: np.ndarray, sensor_high: np.ndarray, block: int = 256) -> None:
        self.n = n
        self.dt = float(dt)
        self.n_substeps = int(n_substeps)
        self.block = int(block)
        self.n_sensors = ns = len(sensor_low)
        self.lo = np.asarray(sensor_low, dtype=np.float64).copy()
        self.hi = np.asarray(sensor_high, dtype=np.float64).copy()
        self.X = np.zeros((3, n))
        self.t = np.zeros(n)
        self.P = np.zeros((len(PARAM_FIELDS), n))
        self.T = np.zeros((6, n))
        self.RW = np.ascontiguousarray(np.tile(reward.as_array()[:, None], (1, n)))
        self.noise = np.zeros((n, self.block, N_NOISE))
        self.cursor = np.full(n, self.block, dtype=np.int64)
        self.CH = np.full((N_NOISE, n), -1, dtype=np.int64)
        self.width = np.zeros(n, dtype=np.int64)
        self.sens_std = np.zeros((4, n))
        self.u_span = np.full(n, float(u_span))
        self.Y = np.zeros((n, 4))
        self.AUX = np.zeros((6, n))
        self.reward = np.zeros(n)
        self.term = np.zeros(n, dtype=np.int64)
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.fault_rngs: list[np.random.Generator | None] = [None] * n
        self.faultsets: list[FaultSet | None] = [None] * n
        self.configs: list[EpisodeConfig | None] = [None] * n
        self._faulty = np.zeros(n, dtype=bool)
        self.any_faulty = False
        self._saturating = np.zeros(n, dtype=bool)
        self.sat = False
        self.fault_active = np.zeros((n, ns), dtype=bool)
        self.fault_label = np.zeros((n, ns), dtype=np.int64)
        self.fault_onset = np.full((n, ns), np.inf)
        self._cache: dict[int, _ConfigArrays] = {}
        self._row = np.zeros(1, dtype=np.int64)

    def _arrays(self, cfg: EpisodeConfig) -> _ConfigArrays:
        arr = self._cache.get(id(cfg))
        if arr is None or arr.cfg is not cfg:
            if len(self._cache) > 4096:
                self._cache.clear()
            arr = self._cache[id(cfg)] = _ConfigArrays(cfg, self.dt)
        return arr

    # ---------------------------------------------------------------- reset
    def reset_row(self, i: int, cfg: EpisodeConfig, rng: np.random.Generator) -> None:
        """Start a new episode in row ``i`` with configuration ``cfg``."""
        arr = self._arrays(cfg)
        self.configs[i] = cfg
        if rng is not self.rngs[i] or arr.width != self.width[i]:
            # A new generator (reset with a seed) or other channels: a new block.
            self.rngs[i] = rng
            self.width[i] = arr.width
            self.cursor[i] = self.block
        self.CH[:, i] = arr.channels
        self.P[:, i] = arr.P
        self.T[:, i] = arr.T
        self.sens_std[:, i] = arr.sens_std
        self.X[:, i] = arr.x0
        self.t[i] = 0.0
        self.AUX[:, i] = (arr.u_hold, arr.u_hold, 0.0, 0.0, 0.0, 0.0)
        self.term[i] = 0
        self.reward[i] = 0.0
        if self._saturating[i] != arr.saturating:
            self._saturating[i] = arr.saturating
            self.sat = bool(self._saturating.any())
        fault_seed = int(rng.integers(0, 2**63 - 1))
        if cfg.faults:
            fault_rng = np.random.default_rng(fault_seed)
            fs = FaultSet(make_faults(list(cfg.faults)), cfg.sensors.names)
            fs.reset(fault_rng)
            self.fault_rngs[i] = fault_rng
            self.faultsets[i] = fs
            self._faulty[i] = True
            self.any_faulty = True
            onsets = np.asarray(fs.onsets, dtype=np.float64)
            self.fault_onset[i] = np.where(np.isnan(onsets), np.inf, onsets)
        elif self._faulty[i]:
            self.fault_rngs[i] = None
            self.faultsets[i] = None
            self._faulty[i] = False
            self.any_faulty = bool(self._faulty.any())
            self.fault_onset[i] = np.inf
            self.fault_active[i] = False
            self.fault_label[i] = 0
        # Initial reading at t = 0 (consumes one noise row).
        if self.cursor[i] >= self.block:
            self._refill(i)
        self._row[0] = i
        observe_rows(self.sat, self.X, self.P, self._row, self.Y, self.AUX)
        k = self.cursor[i]
        self.cursor[i] += 1
        for c in range(1, N_NOISE):
            j = arr.channels[c]
            if j >= 0:
                self.Y[i, c - 1] += arr.sens_std[c - 1] * self.noise[i, k, j]
        if self._faulty[i]:
            self._apply_faults((i,))

    def _refill(self, i: int) -> None:
        w = self.width[i]
        if w:
            self.noise[i, :, :w] = self.rngs[i].standard_normal((self.block, w))
        self.cursor[i] = 0

    # ----------------------------------------------------------------- step
    def step(self, action: np.ndarray, active: np.ndarray) -> None:
        """Advance the ``active`` rows by one control period with ``action`` (n,)."""
        if self.n == 1:  # cheap scalar checks for the single env
            if self.cursor[0] >= self.block:
                self._refill(0)
        else:
            need = self.cursor >= self.block
            if need.any():
                for i in np.flatnonzero(need & active):
                    self._refill(i)
        batch_step(self.sat, self.X, action, self.t, active, self.P, self.T, self.RW,
                   self.noise, self.CH, self.cursor, self.sens_std, self.u_span, self.dt,
                   self.n_substeps, self.Y, self.AUX, self.reward, self.term)
        if self.any_faulty:
            faulty = self._faulty & active
            if faulty.any():
                self._apply_faults(np.flatnonzero(faulty))

    def _apply_faults(self, rows) -> None:
        ns = self.n_sensors
        for i in rows:
            fs = self.faultsets[i]
            t = self.t[i]
            self.Y[i, :ns] = fs.apply(t, self.Y[i, :ns].copy(), self.fault_rngs[i])
            self.fault_active[i] = fs.active(t)
            self.fault_label[i] = fs.labels(t)

    # -------------------------------------------------------------- outputs
    def observation(self) -> np.ndarray:
        """Sensor readings after faults, clipped to the sensors' ranges, (n, n_sensors).

        NaN readings (a ``dropout`` fault with ``value="nan"``) stay NaN.
        """
        return _clip_rows(self.Y, self.lo, self.hi, np.empty((self.n, self.n_sensors)))

    def termination_reason(self, i: int) -> str:
        """Reason string of row ``i``'s terminal code ("" when alive)."""
        return TERMINATION_REASONS[int(self.term[i])]

    def fault_types(self, i: int) -> tuple[str, ...]:
        """Active fault type per sensor of row ``i`` ("none" when healthy)."""
        fs = self.faultsets[i]
        if fs is None:
            return ("none",) * self.n_sensors
        return fs.fault_types(self.t[i])
