"""Batch engine: the state of ``n`` simulated quarter-cars and their per-step glue.

Both :class:`~maglev_gym.env.MaglevEMSEnv` (``n = 1``) and
:class:`~maglev_gym.vector_env.MaglevEMSVectorEnv` run on this class, so a
vector env row and a single env given the same seed and actions produce the
same trajectory bit for bit.

Random numbers. Each row has its own ``numpy.random.Generator`` (the env's
``np_random``, seeded through ``SeedSequence``). When a row gets a new
generator (a reset with a seed) it seeds its compiled noise stream from it
(:func:`maglev_gym.rng.seed_state`); the step kernel then draws the row's track
roughness and sensor noise from that stream, only for the channels in use
(roughness on a rough track; gap, flux, current and accelerometer noise where
their std is not zero), in that order. A reset without a seed continues the
stream. At every reset into a configuration with random faults (``noise``,
``intermittent``, ``coloured_zero``) the row also seeds one compiled stream per
such fault from its generator, in list order (as ``FaultSet.reset`` does for
the fault objects). So a row's randomness depends only on its own seed and on
the steps and resets it has run.

Layout: a structure of arrays (one column per env), see
:mod:`maglev_gym.functional`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_gym import fault_kernel as fk
from maglev_gym.config import EpisodeConfig
from maglev_gym.faults import FAULT_TYPE_IDS, CompiledFault, FaultSet, fault_type_name, make_faults
from maglev_gym.functional import (
    AUX_FIELDS,
    N_NOISE,
    NOISE_CHANNELS,
    READING_FIELDS,
    STATE_FIELDS,
    TERMINATION_REASONS,
    TRACK_FIELDS,
    batch_step,
    clip_rows,
    info_block,
    observe_rows,
    single_step,
    vector_step,
)
from maglev_gym.params import KERNEL_FIELDS
from maglev_gym.reward import RewardSpec
from maglev_gym.rng import seed_state
from maglev_gym.track import roughness_std

__all__ = ["BatchEngine"]


@njit(cache=True)
def _fill_columns(rows, P, p, T, tr, SD, sd, CH, ch, X, x0, AUX, aux0, t, term, reward):
    """Write one configuration's columns into ``rows`` and zero their clocks."""
    for r in range(rows.shape[0]):
        i = rows[r]
        for k in range(p.shape[0]):
            P[k, i] = p[k]
        for k in range(tr.shape[0]):
            T[k, i] = tr[k]
        for k in range(sd.shape[0]):
            SD[k, i] = sd[k]
        for k in range(ch.shape[0]):
            CH[k, i] = ch[k]
        for k in range(x0.shape[0]):
            X[k, i] = x0[k]
        for k in range(aux0.shape[0]):
            AUX[k, i] = aux0[k]
        t[i] = 0.0
        term[i] = 0
        reward[i] = 0.0


@njit(cache=True)
def _refill_observe(sat, rows, P, p, T, tr, SD, sd, CH, ch, X, x0, AUX, aux0, t, term, reward,
                    S, Y):
    """:func:`_fill_columns` then the initial reading of ``rows``, in one compiled call."""
    _fill_columns(rows, P, p, T, tr, SD, sd, CH, ch, X, x0, AUX, aux0, t, term, reward)
    observe_rows(sat, X, P, S, CH, SD, rows, Y, AUX)


class _ConfigArrays:
    """The columns a configuration writes into the engine, computed once per config."""

    __slots__ = ("cfg", "P", "T", "sens_std", "x0", "u_hold", "saturating", "channels", "aux0",
                 "faults_compiled", "fault_onsets", "slots", "random_slots")

    def __init__(self, cfg: EpisodeConfig, dt: float) -> None:
        p = cfg.params
        tr = cfg.track
        s = cfg.sensors
        self.cfg = cfg  # keep alive: the cache is keyed by id()
        self.P = p.as_array()
        track = {"deterministic": 1.0 if tr.deterministic else 0.0,
                 "rough_std": roughness_std(tr, dt), "v_final": tr.final_velocity,
                 "accel_limit": tr.accel_limit, "jerk_limit": tr.jerk_limit,
                 "start_time": tr.start_time}
        self.T = np.array([track[k] for k in TRACK_FIELDS])
        std = {"gap": s.gap_noise, "flux": s.flux_noise, "current": s.current_noise,
               "accel": s.accel_noise}
        self.sens_std = np.array([std[k] for k in READING_FIELDS])
        self.x0 = cfg.initial_vector()
        # the voltage that holds the initial current
        self.u_hold = p.R_eff * self.x0[STATE_FIELDS.index("current")]
        self.saturating = bool(np.isfinite(p.B_sat))
        channels = {"roughness": track["rough_std"] > 0, "gap": s.gap_noise > 0,
                    "flux": s.flux_noise > 0, "current": s.current_noise > 0,
                    "accel": s.accelerometer and s.accel_noise > 0}
        self.channels = np.array([channels[k] for k in NOISE_CHANNELS])
        aux0 = {"u": self.u_hold, "u_cmd": self.u_hold}
        self.aux0 = np.array([aux0.get(k, 0.0) for k in AUX_FIELDS])
        # Faults: the config's validated objects (not built again); compiled
        # types become slot parameters.
        self.faults_compiled = True
        self.fault_onsets = np.full(s.n, np.inf)
        self.slots: tuple[np.ndarray, ...] = ()
        self.random_slots: list[int] = []
        if cfg.faults:
            fl = cfg.faults
            index = {name: k for k, name in enumerate(s.names)}
            for f in fl:  # earliest onset per sensor
                k = index[f.sensor]
                self.fault_onsets[k] = min(self.fault_onsets[k], f.onset)
            self.faults_compiled = all(isinstance(f, CompiledFault) for f in fl)
            if self.faults_compiled:
                self.slots = (
                    np.array([f.kind for f in fl], dtype=np.int64),
                    np.array([index[f.sensor] for f in fl], dtype=np.int64),
                    np.array([f.onset for f in fl]),
                    np.array([f.end for f in fl]),
                    np.array([f.magnitude for f in fl], dtype=np.float64),
                    np.array([f.kernel_params()[0] for f in fl], dtype=np.float64),
                    np.array([f.kernel_params()[1] for f in fl], dtype=np.float64),
                )
                self.random_slots = [k for k, f in enumerate(fl) if f.kind in fk.RANDOM_KINDS]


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
    """

    def __init__(self, n: int, dt: float, n_substeps: int, u_span: float, reward: RewardSpec,
                 sensor_low: np.ndarray, sensor_high: np.ndarray) -> None:
        self.n = n
        self.dt = float(dt)
        self.n_substeps = int(n_substeps)
        self.n_sensors = ns = len(sensor_low)
        self.lo = np.asarray(sensor_low, dtype=np.float64).copy()
        self.hi = np.asarray(sensor_high, dtype=np.float64).copy()
        self.X = np.zeros((len(STATE_FIELDS), n))
        self.t = np.zeros(n)
        self.P = np.zeros((len(KERNEL_FIELDS), n))
        self.T = np.zeros((len(TRACK_FIELDS), n))
        self.RW = np.ascontiguousarray(np.tile(reward.as_array()[:, None], (1, n)))
        self.S = np.zeros((4, n), dtype=np.uint64)
        self.CH = np.zeros((N_NOISE, n), dtype=np.bool_)
        self.sens_std = np.zeros((len(READING_FIELDS), n))
        self.u_span = np.full(n, float(u_span))
        self.Y = np.zeros((n, len(READING_FIELDS)))
        self.AUX = np.zeros((len(AUX_FIELDS), n))
        self.reward = np.zeros(n)
        self.term = np.zeros(n, dtype=np.int64)
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.fault_rngs: list[np.random.Generator | None] = [None] * n
        self.faultsets: list[FaultSet | None] = [None] * n
        self.configs: list[EpisodeConfig | None] = [None] * n
        self.faulty = np.zeros(n, dtype=bool)  # per env: its episode has faults
        self._py_faulty = np.zeros(n, dtype=bool)
        self.any_faulty = False
        # Compiled fault slots (fault_kernel): env i owns slots i*K .. i*K + count[i] - 1.
        self._K = K = 2
        self.fault_count = np.zeros(n, dtype=np.int64)
        self.f_kind = np.zeros(n * K, dtype=np.int64)
        self.f_sensor = np.zeros(n * K, dtype=np.int64)
        self.f_onset = np.full(n * K, np.inf)
        self.f_end = np.full(n * K, np.inf)
        self.f_mag = np.zeros(n * K)
        self.f_p0 = np.zeros(n * K)
        self.f_p1 = np.zeros(n * K)
        self.f_state = np.full((fk.N_STATE, n * K), np.nan)
        self.f_S = np.zeros((4, n * K), dtype=np.uint64)
        self._saturating = np.zeros(n, dtype=bool)
        self.sat = False
        self.fault_active = np.zeros((n, ns), dtype=bool)
        self.fault_label = np.zeros((n, ns), dtype=np.int64)
        self.fault_onset = np.full((n, ns), np.inf)
        self.all_rows = np.ones(n, dtype=bool)
        self._step_all_args: tuple | None = None
        self._cache: dict[int, _ConfigArrays] = {}

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_step_all_args"] = None  # rebuilt from the unpickled arrays on the next step
        return state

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
        self.reset_rows(np.array([i], dtype=np.int64), [cfg], [rng])

    def reset_rows(self, rows: np.ndarray, cfgs: list[EpisodeConfig],
                   rngs: list[np.random.Generator]) -> None:
        """Start new episodes in ``rows`` (int array) with one config and generator each."""
        for i, cfg, rng in zip(rows.tolist(), cfgs, rngs, strict=True):
            self.configs[i] = cfg
            if rng is not self.rngs[i]:  # a new generator (reset with a seed): new stream
                self.rngs[i] = rng
                self.S[:, i] = seed_state(rng)
            if cfg.faults or self.faulty[i]:
                self._set_faults(i, cfg, rng)
        first = cfgs[0]
        if all(c is first for c in cfgs):  # the common case: one configuration
            groups = [(rows, self._arrays(first))]
        else:
            groups = [(rows[k : k + 1], self._arrays(c)) for k, c in enumerate(cfgs)]
        for cols, a in groups:
            _fill_columns(cols, self.P, a.P, self.T, a.T, self.sens_std, a.sens_std, self.CH,
                          a.channels, self.X, a.x0, self.AUX, a.aux0, self.t, self.term,
                          self.reward)
            if a.saturating or self.sat:
                self._saturating[cols] = a.saturating
                self.sat = bool(self._saturating.any())
        # Initial reading at t = 0.
        observe_rows(self.sat, self.X, self.P, self.S, self.CH, self.sens_std, rows, self.Y,
                     self.AUX)
        if self.any_faulty:
            faulty = [i for i in rows.tolist() if self.faulty[i]]
            if faulty:
                self._apply_faults(faulty)

    def reset_rows_kept(self, rows: np.ndarray, cfg: EpisodeConfig) -> None:
        """:meth:`reset_rows` where every row keeps its configuration ``cfg`` and its generator
        and nothing is faulty (``cfg`` has no faults, no row is faulty): a fixed-scenario
        autoreset, in one compiled call. The caller guarantees these conditions."""
        a = self._arrays(cfg)
        _refill_observe(self.sat, rows, self.P, a.P, self.T, a.T, self.sens_std, a.sens_std,
                        self.CH, a.channels, self.X, a.x0, self.AUX, a.aux0, self.t, self.term,
                        self.reward, self.S, self.Y)

    def _set_faults(self, i: int, cfg: EpisodeConfig, rng: np.random.Generator) -> None:
        self.fault_count[i] = 0
        self.faultsets[i] = None
        self.fault_rngs[i] = None
        self.fault_active[i] = False
        self.fault_label[i] = 0
        if not cfg.faults:
            self.faulty[i] = False
            self._py_faulty[i] = False
            self.any_faulty = bool(self.faulty.any())
            self.fault_onset[i] = np.inf
            return
        arr = self._arrays(cfg)
        self.faulty[i] = True
        self.any_faulty = True
        self.fault_onset[i] = arr.fault_onsets
        if arr.faults_compiled:
            # Compiled slots; the random ones get streams seeded from the env's
            # generator, in list order, exactly as FaultSet.reset(rng) seeds them.
            self._py_faulty[i] = False
            m = len(arr.slots[0])
            self._ensure_slots(m)
            j0 = i * self._K
            sl = slice(j0, j0 + m)
            (self.f_kind[sl], self.f_sensor[sl], self.f_onset[sl], self.f_end[sl],
             self.f_mag[sl], self.f_p0[sl], self.f_p1[sl]) = arr.slots
            self.f_state[:, sl] = fk.initial_state()[:, None]
            for k in arr.random_slots:
                self.f_S[:, j0 + k] = seed_state(rng)
            self.fault_count[i] = m
        else:  # a user-registered fault type: fresh copies of its Python objects step it
            self._py_faulty[i] = True
            fs = FaultSet(make_faults(list(cfg.faults)), cfg.sensors.names)
            fs.reset(rng)
            self.faultsets[i] = fs
            self.fault_rngs[i] = rng

    def _ensure_slots(self, k: int) -> None:
        """Grow the per-env fault slots to at least ``k`` (keeping existing ones)."""
        if k <= self._K:
            return
        n, K, K2 = self.n, self._K, max(k, 2 * self._K)

        def grow(a, fill):
            b = np.full(a.shape[:-1] + (n * K2,), fill, dtype=a.dtype)
            b.reshape(a.shape[:-1] + (n, K2))[..., :K] = a.reshape(a.shape[:-1] + (n, K))
            return b

        self.f_kind, self.f_sensor = grow(self.f_kind, 0), grow(self.f_sensor, 0)
        self.f_onset, self.f_end = grow(self.f_onset, np.inf), grow(self.f_end, np.inf)
        self.f_mag, self.f_p0, self.f_p1 = grow(self.f_mag, 0), grow(self.f_p0, 0), grow(
            self.f_p1, 0)
        self.f_state, self.f_S = grow(self.f_state, np.nan), grow(self.f_S, 0)
        self._K = K2

    # ----------------------------------------------------------------- step
    def step(self, action: np.ndarray, active: np.ndarray) -> None:
        """Advance the ``active`` rows by one control period with ``action`` (n,)."""
        batch_step(self.sat, self.X, action, self.t, active, self.P, self.T, self.RW, self.S,
                   self.CH, self.sens_std, self.u_span, self.dt, self.n_substeps, self.Y,
                   self.AUX, self.reward, self.term)
        if self.any_faulty:
            faulty = self.faulty & active
            if faulty.any():
                self._apply_faults(np.flatnonzero(faulty))

    def step_all(self, action: np.ndarray, obs: np.ndarray, block: np.ndarray) -> None:
        """:meth:`step` of every row, writing the observation (:meth:`observation`) into
        ``obs`` (n, n_sensors) and the info block (:meth:`info_block`) into ``block``
        (10, n): one compiled call (``functional.single_step``) on a healthy episode."""
        faults = self.any_faulty
        args = self._step_all_args
        if args is None or args[1] is not action or args[-2] is not obs or args[-1] is not block:
            # The arrays are never replaced: their tuple is built once per set of outputs.
            args = self._step_all_args = (
                self.X, action, self.t, self.all_rows, self.P, self.T, self.RW, self.S, self.CH,
                self.sens_std, self.u_span, self.dt, self.n_substeps, self.Y, self.AUX,
                self.reward, self.term, self.lo, self.hi, obs, block)
        single_step(self.sat, not faults, *args)
        if faults:
            self._apply_faults(np.flatnonzero(self.faulty))
            clip_rows(self.Y, self.lo, self.hi, obs)

    def step_vector(self, action: np.ndarray, active: np.ndarray, steps: np.ndarray,
                    limits: np.ndarray):
        """:meth:`step` with the vector env's bookkeeping (see ``functional.vector_step``).

        Returns:
            ``(obs, rewards, terminated, truncated, autoreset, block, n_terminated,
            n_autoreset)``, all fresh arrays.
        """
        n = self.n
        terminated = np.empty(n, dtype=np.bool_)
        truncated = np.empty(n, dtype=np.bool_)
        autoreset = np.empty(n, dtype=np.bool_)
        rewards = np.empty(n)
        obs = np.empty((n, self.n_sensors))
        block = np.empty((10, n))
        faults = self.any_faulty
        n_term, n_reset = vector_step(
            self.sat, self.X, action, self.t, active, self.P, self.T, self.RW, self.S, self.CH,
            self.sens_std, self.u_span, self.dt, self.n_substeps, self.Y, self.AUX, self.reward,
            self.term, steps, limits, self.lo, self.hi, not faults, terminated, truncated,
            rewards, autoreset, obs, block)
        if faults:
            faulty = self.faulty & active
            if faulty.any():
                self._apply_faults(np.flatnonzero(faulty))
            obs = self.observation()
        return obs, rewards, terminated, truncated, autoreset, block, n_term, n_reset

    def _apply_faults(self, rows) -> None:
        rows = np.asarray(rows, dtype=np.int64)
        fk.apply_slots(rows, self.t, self.Y, self.fault_count, self.f_kind, self.f_sensor,
                       self.f_onset, self.f_end, self.f_mag, self.f_p0, self.f_p1,
                       self.f_state, self.f_S, self.fault_label, self.fault_active)
        if self._py_faulty.any():
            ns = self.n_sensors
            for i in rows.tolist():
                fs = self.faultsets[i]
                if fs is None:
                    continue
                t = self.t[i]
                self.Y[i, :ns] = fs.apply(t, self.Y[i, :ns].copy(), self.fault_rngs[i])
                labels = fs.labels(t)  # 0 = healthy; non-zero exactly while a window is on
                self.fault_label[i] = labels
                self.fault_active[i] = labels != 0

    # -------------------------------------------------------------- outputs
    def observation(self) -> np.ndarray:
        """Sensor readings after faults, clipped to the sensors' ranges, (n, n_sensors).

        NaN readings (a ``dropout`` fault with ``value="nan"``) stay NaN.
        """
        return clip_rows(self.Y, self.lo, self.hi, np.empty((self.n, self.n_sensors)))

    def info_block(self, block: np.ndarray) -> np.ndarray:
        """Every row's ground truth into ``block`` (10, n), see
        :data:`~maglev_gym.functional.INFO_BLOCK_FIELDS`; returns ``block``."""
        info_block(self.t, self.X, self.AUX, self.P, block)
        return block

    def termination_reason(self, i: int) -> str:
        """Reason string of row ``i``'s terminal code ("" when alive)."""
        return TERMINATION_REASONS[int(self.term[i])]

    def fault_types(self, i: int) -> tuple[str, ...]:
        """Active fault type per sensor of row ``i`` ("none" when healthy)."""
        return tuple(fault_type_names()[self.fault_label[i]].tolist())

    @property
    def python_faults(self) -> bool:
        """Some row's faults are stepped in Python (a user-registered fault type), not
        by the compiled slots (:func:`~maglev_gym.fault_kernel.apply_slots`)."""
        return bool(self._py_faulty.any())


def fault_type_names() -> np.ndarray:
    """Fault type name of each label id (0 = "none"), as a fixed-width str array."""
    global _NAMES
    if _NAMES is None or len(_NAMES) != len(FAULT_TYPE_IDS):
        _NAMES = np.array([fault_type_name(k) for k in range(len(FAULT_TYPE_IDS))])
    return _NAMES


_NAMES: np.ndarray | None = None
