"""Batch engine: the state of ``n`` simulated quarter-cars and their per-step glue.

Both :class:`~maglev_gym.env.MaglevEMSEnv` (``n = 1``) and
:class:`~maglev_gym.vector_env.MaglevEMSVectorEnv` run on this class, so a
vector env row and a single env given the same seed and actions produce the
same trajectory bit for bit.

Random numbers. Each row has its own ``numpy.random.Generator`` (the env's
``np_random``). At a row's reset it draws, in this order: one integer that
seeds the row's *fault* generator, then a block of ``block x 5`` standard
normals (roughness, gap, flux, current and accel noise); a new block is drawn
whenever one is used up. So a row's stream depends only on its own generator
and on how many steps it has run.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_gym.config import EpisodeConfig
from maglev_gym.faults import FaultSet, make_faults
from maglev_gym.functional import N_NOISE, TERMINATION_REASONS, batch_step
from maglev_gym.params import PARAM_FIELDS, PARAM_INDEX
from maglev_gym.physics import _deriv_scalar, _flux_scalar
from maglev_gym.reward import RewardSpec
from maglev_gym.track import roughness_std

__all__ = ["BatchEngine"]

_U_MIN = PARAM_INDEX["u_min"]


@njit(cache=True)
def _observe_rows(x, P, rows, y_out):
    for r in range(rows.shape[0]):
        i = rows[r]
        c, v, g = x[i, 0], x[i, 1], x[i, 2]
        y_out[i, 0] = g
        y_out[i, 1] = _flux_scalar(c, g, P[i])[0]
        y_out[i, 2] = c
        y_out[i, 3] = _deriv_scalar(c, v, g, 0.0, 0.0, P[i])[1]


@njit(cache=True)
def _clip_rows(y, lo, hi, out):
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            v = y[i, j]
            if v < lo[i, j]:
                v = lo[i, j]
            elif v > hi[i, j]:
                v = hi[i, j]
            out[i, j] = v
    return out


class BatchEngine:
    """Arrays and per-row objects of ``n`` environments.

    Args:
        n: Number of rows.
        dt: Control period [s].
        n_substeps: RK4 substeps per period.
        u_span: Volts per unit action.
        reward: Reward and termination settings.
        n_sensors: Observed sensors (3, or 4 with the accelerometer).
        block: Steps of random numbers drawn at a time per row.
    """

    def __init__(self, n: int, dt: float, n_substeps: int, u_span: float, reward: RewardSpec,
                 n_sensors: int, block: int = 256) -> None:
        self.n = n
        self.dt = float(dt)
        self.n_substeps = int(n_substeps)
        self.block = int(block)
        self.n_sensors = n_sensors
        self.x = np.zeros((n, 3))
        self.t = np.zeros(n)
        self.P = np.zeros((n, len(PARAM_FIELDS)))
        self.T = np.zeros((n, 6))
        self.RW = np.tile(reward.as_array(), (n, 1))
        self.noise = np.zeros((n, self.block, N_NOISE))
        self.cursor = np.full(n, self.block, dtype=np.int64)
        self.sens_std = np.zeros((n, 4))
        self.u_span = np.full(n, float(u_span))
        self.lo = np.zeros((n, n_sensors))
        self.hi = np.zeros((n, n_sensors))
        self.y = np.zeros((n, 4))
        self.clean = np.zeros((n, 4))
        self.aux = np.zeros((n, 6))
        self.aux[:, 0] = np.nan
        self.reward = np.zeros(n)
        self.term = np.zeros(n, dtype=np.int64)
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.fault_rngs: list[np.random.Generator | None] = [None] * n
        self.faultsets: list[FaultSet | None] = [None] * n
        self.configs: list[EpisodeConfig | None] = [None] * n
        self._faulty = np.zeros(n, dtype=bool)
        self.any_faulty = False
        self.fault_active = np.zeros((n, n_sensors), dtype=bool)
        self.fault_label = np.zeros((n, n_sensors), dtype=np.int64)
        self.fault_onset = np.full((n, n_sensors), np.inf)
        self.sensor_names: tuple[str, ...] = ()

    # ---------------------------------------------------------------- reset
    def reset_row(self, i: int, cfg: EpisodeConfig, rng: np.random.Generator) -> None:
        """Start a new episode in row ``i`` with configuration ``cfg``."""
        p = cfg.params
        self.configs[i] = cfg
        self.rngs[i] = rng
        self.sensor_names = cfg.sensors.names
        self.P[i] = p.as_array()
        tr = cfg.track
        self.T[i] = (
            1.0 if tr.deterministic else 0.0,
            roughness_std(tr, self.dt),
            tr.final_velocity,
            tr.accel_limit,
            tr.jerk_limit,
            tr.start_time,
        )
        s = cfg.sensors
        self.sens_std[i] = (s.gap_noise, s.flux_noise, s.current_noise, s.accel_noise)
        self.lo[i] = s.low
        self.hi[i] = s.high
        self.x[i] = cfg.initial_vector()
        self.t[i] = 0.0
        u_hold = p.R_eff * self.x[i, 0]  # the voltage that holds the initial current
        self.aux[i] = (u_hold, u_hold, 0.0, 0.0, 0.0, 0.0)
        self.term[i] = 0
        self.reward[i] = 0.0
        fault_rng = np.random.default_rng(int(rng.integers(0, 2**63 - 1)))
        self.fault_rngs[i] = fault_rng
        self._refill(i)
        if cfg.faults:
            fs = FaultSet(make_faults(list(cfg.faults)), s.names)
            fs.reset(fault_rng)
            self.faultsets[i] = fs
            self._faulty[i] = True
            self.any_faulty = True
            onsets = np.asarray(fs.onsets, dtype=np.float64)
            self.fault_onset[i] = np.where(np.isnan(onsets), np.inf, onsets)
        else:
            self.faultsets[i] = None
            self._faulty[i] = False
            self.any_faulty = bool(self._faulty.any())
            self.fault_onset[i] = np.inf
        # Initial reading at t = 0 (consumes one noise row).
        rows = np.array([i], dtype=np.int64)
        _observe_rows(self.x, self.P, rows, self.clean)
        nz = self.noise[i, self.cursor[i]]
        self.cursor[i] += 1
        self.y[i] = self.clean[i] + self.sens_std[i] * nz[1:]
        self.aux[i, 4] = self.clean[i, 1]
        self.aux[i, 3] = self.clean[i, 3]
        self._apply_faults(rows)

    def _refill(self, i: int) -> None:
        self.noise[i] = self.rngs[i].standard_normal((self.block, N_NOISE))
        self.cursor[i] = 0

    # ----------------------------------------------------------------- step
    def step(self, action: np.ndarray, active: np.ndarray) -> None:
        """Advance the ``active`` rows by one control period with ``action`` (n,)."""
        if self.n == 1:  # cheap scalar checks for the single env
            if self.cursor[0] >= self.block:
                self._refill(0)
        else:
            need = active & (self.cursor >= self.block)
            if need.any():
                for i in np.flatnonzero(need):
                    self._refill(i)
        batch_step(self.x, action, self.t, active, self.P, self.T, self.RW, self.noise,
                   self.cursor, self.sens_std, self.u_span, self.dt, self.n_substeps,
                   self.x, self.y, self.aux, self.reward, self.term)
        if self.any_faulty:
            faulty = self._faulty & active
            if faulty.any():
                self._apply_faults(np.flatnonzero(faulty))

    def _apply_faults(self, rows) -> None:
        ns = self.n_sensors
        for i in rows:
            fs = self.faultsets[i]
            if fs is None:
                self.fault_active[i] = False
                self.fault_label[i] = 0
                continue
            t = self.t[i]
            self.y[i, :ns] = fs.apply(t, self.y[i, :ns].copy(), self.fault_rngs[i])
            self.fault_active[i] = fs.active(t)
            self.fault_label[i] = fs.labels(t)

    # -------------------------------------------------------------- outputs
    def observation(self) -> np.ndarray:
        """Sensor readings after faults, clipped to the sensors' ranges, (n, n_sensors).

        NaN readings (a ``dropout`` fault with ``value="nan"``) stay NaN.
        """
        return _clip_rows(self.y, self.lo, self.hi, np.empty((self.n, self.n_sensors)))

    def termination_reason(self, i: int) -> str:
        """Reason string of row ``i``'s terminal code ("" when alive)."""
        return TERMINATION_REASONS[int(self.term[i])]

    def fault_types(self, i: int) -> tuple[str, ...]:
        """Active fault type per sensor of row ``i`` ("none" when healthy)."""
        fs = self.faultsets[i]
        if fs is None:
            return ("none",) * self.n_sensors
        return fs.fault_types(self.t[i])
