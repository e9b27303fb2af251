"""The fault-tolerant gap source and controller (:mod:`baselines.fdi`).

:class:`FaultTolerantGap`: the FDI as a :class:`~baselines.controllers.FluxGapSource`
(per-env state rows, the compiled :func:`~baselines.fdi.kernel.fdi_step`, the
diagnosis and signals read from its rows). :class:`FTCController`: the classical
cascade fed by it (voted gap for the outer loop, reconfigured flux for the
inner one). :func:`ftc_controller` makes any classical design fault-tolerant;
:func:`paper_ftc` is the source's.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from baselines.controllers import ClassicalController
from baselines.fdi.kernel import (
    SENSORS,
    STATE_FIELDS,
    STATE_INDEX,
    coefficient_vector,
    fdi_step,
    initial_row,
    isolate_row,
)
from baselines.fdi.thresholds import FDIError, FDIThresholds, check_positive
from baselines.gains import (
    FDI_TRAINED_BY,
    PAPER_GAINS,
    ClassicalGains,
    ControllerError,
    design_trained_by,
    load_gains,
)
from baselines.kalman import SteadyStateKalman
from maglev_gym.evaluation import UNKNOWN_TYPE, Diagnosis
from maglev_gym.params import EMSParams
from maglev_gym.sensors import SensorSpec

__all__ = ["FaultTolerantGap", "FTCController", "ftc_controller", "paper_ftc"]

_MASK = STATE_INDEX["isolated_mask"]


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class FaultTolerantGap:
    """Gap source with Kalman estimate, analytic redundancy, FDI and voting (:mod:`baselines.fdi`).

    Implements :class:`baselines.controllers.FluxGapSource` (batched; per-env
    state of :data:`~baselines.fdi.kernel.STATE_FIELDS`, ``n_states = 40``;
    ``obs_columns = ("gap", "flux", "current")``; :meth:`step_into` advances the
    rows in place and gives the voted gap and the inner loop's flux) and the
    diagnosis methods ``diagnosis(state)`` / ``signals(state)`` on its own state
    rows.

    Args:
        params: Plant parameters (operating point, coil constants).
        dt: Control period [s].
        thresholds: :class:`FDIThresholds`, a dict of its fields, a path to a
            calibration JSON, or ``None`` (the calibrated default file, else
            the class defaults).
        kalman: The estimator (default ``SteadyStateKalman(params, dt)``).
        isolate_flux_current: Apply the flux/current isolation rules (default
            True); False: every detection isolates the gap sensor.
        suspect_exclusion: Exclude a gap reading whose test is above threshold
            but not yet confirmed (default True).
        b_min: Flux [T] at or below which the calculated gap is invalid.
        gap_clip: Every gap signal is clipped to ``[-gap_clip, gap_clip]`` [m].
        sensors: The sensors' measuring ranges (:class:`~maglev_gym.sensors.SensorSpec`
            or its dict; default the env's): a reading that is not finite or not
            strictly inside its range (the env clips to the range, so a saturated
            reading sits on an end) isolates that sensor at once.
        r_learn: Start-up window [s] over which the coil resistance is estimated
            (the mean of ``u - L dI/dt - N A dB/dt`` over the mean current) with
            the circuit tests off (default :attr:`R_LEARN`, 0.4 s; faults with an
            earlier onset are partly learnt as resistance); ``0`` disables the
            estimate (the nominal ``R`` throughout).
        r_tau: Time constant [s] with which the estimate then keeps tracking a slow
            drift (frozen once an alarm is raised, while a test is above its
            threshold or the circuit test above half of it); ``0`` (default): the
            estimate is held after the start-up window (a gradient transition
            biases a running estimate by up to about 1 ohm; the coil heats over
            minutes, so within an episode R is constant).
        external_isolation: The isolated set comes from outside (default False):
            the residual isolation rules 1-4 and the ``r_ec`` alarm are off, an
            invalid reading still isolates its sensor (rule 0), and
            :meth:`isolate` adds sensors to the set (a learned detector, or the
            ground truth when flying a data-collection loop); the vote and the
            reconfiguration from the set are unchanged.
    """

    R_LEARN: float = 0.4
    """Default start-up window [s] of the coil-resistance estimate."""
    n_states = len(STATE_FIELDS)
    obs_columns: tuple[str, ...] = SENSORS

    def __init__(self, params: EMSParams | None = None, dt: float = 1e-3,
                 thresholds: FDIThresholds | dict | str | Path | None = None,
                 kalman: SteadyStateKalman | None = None, isolate_flux_current: bool = True,
                 suspect_exclusion: bool = True, b_min: float = 0.05,
                 gap_clip: float = 0.1, sensors: SensorSpec | dict | None = None,
                 r_learn: float | None = None, r_tau: float = 0.0,
                 external_isolation: bool = False) -> None:
        self.params = params or EMSParams()
        self.dt = check_positive("dt", dt, "s")
        if thresholds is None:
            th = FDIThresholds.default()
        elif isinstance(thresholds, FDIThresholds):
            th = thresholds
        elif isinstance(thresholds, dict):
            th = FDIThresholds.from_dict(thresholds)
        elif isinstance(thresholds, (str, Path)):
            th = FDIThresholds.load(thresholds)
        else:
            raise FDIError(
                "thresholds must be FDIThresholds, a dict, a path or None, got "
                f"{type(thresholds).__name__}"
            )
        self.thresholds = th
        self.kalman = kalman or SteadyStateKalman(self.params, self.dt)
        if abs(self.kalman.dt - self.dt) > 1e-12:
            raise FDIError(f"kalman.dt = {self.kalman.dt!r} s differs from dt = {self.dt!r} s")
        self.isolate_flux_current = bool(isolate_flux_current)
        self.suspect_exclusion = bool(suspect_exclusion)
        self.external_isolation = bool(external_isolation)
        self.b_min = check_positive("b_min", b_min, "T")
        self.gap_clip = check_positive("gap_clip", gap_clip, "m")
        if sensors is None:
            sensors = SensorSpec()
        elif not isinstance(sensors, SensorSpec):
            sensors = SensorSpec.from_dict(sensors)
        self.sensors: SensorSpec = sensors
        if r_learn is None:
            r_learn = self.R_LEARN
        self.r_learn = 0.0 if r_learn == 0 else check_positive("r_learn", r_learn, "s")
        self.r_tau = 0.0 if r_tau == 0 else check_positive("r_tau", r_tau, "s")
        p = self.params
        kf = self.kalman
        self._F = np.ascontiguousarray(kf.Ad, dtype=np.float64)
        self._G = np.ascontiguousarray(kf.Bud[:, 0], dtype=np.float64)
        self._H = np.ascontiguousarray(kf.C, dtype=np.float64)
        self._K = np.ascontiguousarray(kf.K, dtype=np.float64)
        self._coef = coefficient_vector({
            "G_o": p.G_o, "B_o": p.B_o, "I_o": p.I_o, "k_mag": p.G_o * p.B_o / p.I_o,
            "b_min": self.b_min, "gap_clip": self.gap_clip,
            "R": p.R_eff, "L": p.L, "NA": p.N * p.A, "dt": self.dt, "u_o": p.u_o,
            "a_gap": 1.0 - math.exp(-self.dt / th.tau_gap),
            "a_u": 1.0 - math.exp(-self.dt / th.tau_u),
            "h_me": th.h_me, "h_mc": th.h_mc, "h_ec": th.h_ec, "h_u": th.h_u,
            "persistence": float(th.persistence), "persistence_u": float(th.persistence_u),
            "isolate_flux_current": 1.0 if self.isolate_flux_current else 0.0,
            "suspect_exclusion": 1.0 if self.suspect_exclusion else 0.0,
            "gap_lo": self.sensors.gap_range[0], "gap_hi": self.sensors.gap_range[1],
            "flux_lo": self.sensors.flux_range[0], "flux_hi": self.sensors.flux_range[1],
            "current_lo": self.sensors.current_range[0],
            "current_hi": self.sensors.current_range[1],
            "R_learn_steps": float(round(self.r_learn / self.dt)) if self.r_learn else 0.0,
            "a_R": (1.0 - math.exp(-self.dt / self.r_tau)) if self.r_learn and self.r_tau
            else 0.0,
            "external_isolation": 1.0 if self.external_isolation else 0.0,
        })
        self._row0 = initial_row(p)
        self._step_constants = tuple(_read_only(a) for a in (self._F, self._G, self._H,
                                                             self._K, self._coef))

    @property
    def step_constants(self) -> tuple[np.ndarray, ...]:
        """``(F, Gv, H, K, coef)``: the Kalman model, its gain and the coefficient vector
        that :func:`~baselines.fdi.kernel.fdi_step` takes beside the rows (read-only: a
        compiled loop that calls the kernel itself, e.g. :mod:`training.fdi.fused`)."""
        return self._step_constants

    # ------------------------------------------------------- GapSource protocol
    def initial_state(self, n_envs: int) -> np.ndarray:
        """Healthy state at the operating point, shape ``(n_envs, n_states)``."""
        return np.tile(self._row0, (int(n_envs), 1))

    def update(self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One FDI step: ``(gap_used (n,), flux_used (n,), new_state (n, n_states))``.

        Args:
            obs: ``(n, obs_dim >= 3)`` absolute readings ``[gap, flux, current, ...]``.
            u_prev: ``(n,)`` absolute voltage applied over the last period [V].
            state: ``(n, n_states)`` state rows (not modified).

        Raises:
            FDIError: wrong shapes.
        """
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] < 3:
            raise FDIError(f"obs must have shape (n_envs, >=3) [gap, flux, current], "
                           f"got {obs.shape}")
        n = obs.shape[0]
        st = np.array(state, dtype=np.float64, copy=True)
        if st.shape != (n, self.n_states):
            raise FDIError(f"state must have shape ({n}, {self.n_states}), got {st.shape}")
        u = np.ascontiguousarray(np.broadcast_to(np.asarray(u_prev, dtype=np.float64), (n,)))
        out = np.empty((n, 2))
        fdi_step(obs, u, st, self._F, self._G, self._H, self._K, self._coef, out)
        return out[:, 0].copy(), out[:, 1].copy(), st

    def step_into(self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray,
                  out: np.ndarray) -> None:
        """FluxGapSource: one FDI step in place on ``state`` (the controller's rows, unchecked).

        Writes ``[gap_used, flux_used]`` into ``out`` ``(n, 2)``; ``obs`` ``(n, >= 3)``
        float64 ``[gap, flux, current, ...]``.
        """
        if not obs.flags.c_contiguous:
            obs = np.ascontiguousarray(obs)
        fdi_step(obs, u_prev, state, self._F, self._G, self._H, self._K, self._coef, out)

    def __call__(self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """GapSource: ``(gap_used (n,), new_state (n, n_states))``."""
        gap, _, st = self.update(obs, u_prev, state)
        return gap, st

    def isolate(self, state: np.ndarray, mask: np.ndarray) -> None:
        """Add sensors to the isolated sets of the FDI rows ``state`` (in place).

        As the kernel's own isolation: the first isolated sensor is kept in
        ``isolated``, two or more isolated sensors raise ``failsafe``, and the
        alarm is raised (its step: the last sample processed) where it was not.
        Meant for ``external_isolation=True``; sensors are never removed
        (latched until the env's ``episode_start``).

        Args:
            state: ``(n, n_states)`` float64 FDI rows, modified in place (e.g. the
                view :meth:`~baselines.controllers.ClassicalController.gap_source_state`
                returns).
            mask: ``(n, len(SENSORS))`` bool, the sensors to add.

        Raises:
            FDIError: wrong shapes or dtype.
        """
        if not isinstance(state, np.ndarray) or state.dtype != np.float64 or state.ndim != 2 \
                or state.shape[1] != self.n_states:
            raise FDIError(f"state must be a float64 array of shape (n, {self.n_states}), got "
                           f"{getattr(state, 'shape', type(state).__name__)}")
        m = np.asarray(mask, dtype=bool)
        if m.shape != (state.shape[0], len(SENSORS)):
            raise FDIError(f"mask must have shape ({state.shape[0]}, {len(SENSORS)}), "
                           f"got {m.shape}")
        bits = m.astype(np.int64) @ (1 << np.arange(len(SENSORS)))
        old = np.rint(state[:, _MASK]).astype(np.int64)
        for j in np.flatnonzero((old | bits) != old):
            isolate_row(state[j], int(bits[j]))  # the kernel's rule, in place on the row

    # ------------------------------------------------------------ diagnosis
    def _rows(self, state: np.ndarray) -> np.ndarray:
        st = np.atleast_2d(np.asarray(state, dtype=np.float64))
        if st.shape[1] != self.n_states:
            raise FDIError(f"state must have {self.n_states} columns, got shape {st.shape}")
        return st

    def diagnosis(self, state: np.ndarray) -> Diagnosis:
        """``Diagnosis(alarm bool (n,), isolated int (n,): the first isolated sensor, 0 gap,
        1 flux, 2 current, -1 none; fault_type (n,); isolated_mask (n, 3) bool)``: the voting
        FDI isolates sensors but does not tell the fault's type, so ``fault_type`` is
        ``UNKNOWN_TYPE`` (-1) wherever it alarms, 0 elsewhere."""
        st = self._rows(state)
        alarm = st[:, STATE_INDEX["alarm"]] > 0.5
        iso = np.rint(st[:, STATE_INDEX["isolated"]]).astype(np.int64)
        ftype = np.where(alarm, UNKNOWN_TYPE, 0).astype(np.int64)
        return Diagnosis(alarm, iso, ftype, self.isolated_mask(st))

    def isolated_mask(self, state: np.ndarray) -> np.ndarray:
        """The isolated sensors, ``(n, len(SENSORS))`` bool (column k: ``SENSORS[k]``)."""
        bits = np.rint(self._rows(state)[:, STATE_INDEX["isolated_mask"]]).astype(np.int64)
        return (bits[:, None] >> np.arange(len(SENSORS))) & 1 == 1

    def failsafe(self, state: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: the analytic redundancy is exhausted (two sensors isolated, or
        faults that the residuals cannot tell apart); the loop runs on what is left
        (package docstring) and the alarm is raised."""
        return self._rows(state)[:, STATE_INDEX["failsafe"]] > 0.5

    def signals(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Internal signals of the last step, each ``(n,)``.

        Keys: ``gap_measured``, ``gap_estimated``, ``gap_calculated``,
        ``gap_used`` [m], ``flux_used`` [T], the smoothed residuals
        ``residual_me``, ``residual_mc``, ``residual_ec`` [m] and
        ``residual_circuit``, ``residual_circuit_flux_free`` (virtual flux from
        current and measured gap) and ``residual_circuit_current_free`` (virtual
        current from flux and measured gap) [V], ``alarm_time_steps`` (step index of the
        first confirmed test since reset, -1 if none) and ``failsafe`` (1.0 once
        the analytic redundancy is exhausted, else 0.0) and ``R_estimate``
        (the online coil-resistance estimate [ohm]).
        """
        st = self._rows(state)
        out = {n: st[:, STATE_INDEX[n]].copy() for n in
               ("gap_measured", "gap_estimated", "gap_calculated", "gap_used", "flux_used")}
        out["residual_me"] = st[:, STATE_INDEX["s_me"]].copy()
        out["residual_mc"] = st[:, STATE_INDEX["s_mc"]].copy()
        out["residual_ec"] = st[:, STATE_INDEX["s_ec"]].copy()
        out["residual_circuit"] = st[:, STATE_INDEX["s_u"]].copy()
        out["alarm_time_steps"] = st[:, STATE_INDEX["alarm_step"]].copy()
        out["residual_circuit_flux_free"] = st[:, STATE_INDEX["s_ub"]].copy()
        out["residual_circuit_current_free"] = st[:, STATE_INDEX["s_ui"]].copy()
        out["failsafe"] = st[:, STATE_INDEX["failsafe"]].copy()
        out["R_estimate"] = st[:, STATE_INDEX["R_hat"]].copy()
        return out


class FTCController(ClassicalController):
    """Classical controller fed by a :class:`FaultTolerantGap` (voting + reconfiguration).

    As :class:`~baselines.controllers.ClassicalController`, with the FDI's
    ``gap_used`` for the outer loop and ``flux_used`` (the measured flux, or
    the virtual flux once the flux sensor is isolated) for the inner loop.
    Also a Diagnoser: :meth:`diagnosis` and :meth:`signals` read the gap-source
    columns of the state ``predict`` returned. ``predict`` is
    :meth:`ClassicalController.predict` with ``source_flux=True`` (the FDI's
    public :meth:`FaultTolerantGap.step_into`); the observation needs at least
    ``[gap, flux, current]``.

    Args:
        gains: Controller gains (default :data:`PAPER_GAINS`).
        params: Plant parameters.
        dt: Control period [s].
        gap_source: The FDI (default ``FaultTolerantGap(params, dt)``).
        **kwargs: Passed to :class:`ClassicalController` (``u_span``, ``method``,
            ``anti_windup``).
    """

    def __init__(self, gains: ClassicalGains = PAPER_GAINS, params: EMSParams | None = None,
                 dt: float = 1e-3, gap_source: FaultTolerantGap | None = None,
                 **kwargs: Any) -> None:
        params = params or EMSParams()
        gs = gap_source if gap_source is not None else FaultTolerantGap(params, dt)
        if not isinstance(gs, FaultTolerantGap):
            raise ControllerError(
                f"FTCController needs a FaultTolerantGap, got {type(gs).__name__}"
            )
        super().__init__(gains, params=params, dt=dt, gap_source=gs, source_flux=True, **kwargs)
        self.fdi: FaultTolerantGap = gs

    def diagnosis(self, state: np.ndarray | None = None) -> Diagnosis:
        """``Diagnosis(alarm, isolated, fault_type)``; see :meth:`FaultTolerantGap.diagnosis`."""
        return self.fdi.diagnosis(self.gap_source_state(state))

    def signals(self, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Internal signals; see :meth:`FaultTolerantGap.signals`."""
        return self.fdi.signals(self.gap_source_state(state))


GS_KEYS: tuple[str, ...] = ("isolate_flux_current", "suspect_exclusion", "b_min", "gap_clip",
                             "kalman", "sensors", "r_learn", "r_tau", "external_isolation")
"""Keyword arguments of :func:`ftc_controller` that go to :class:`FaultTolerantGap`."""


def ftc_controller(gains: ClassicalGains | str | Path, params: EMSParams | None = None,
                   dt: float = 1e-3,
                   thresholds: FDIThresholds | dict | str | Path | None = None,
                   **kwargs: Any) -> FTCController:
    """Any classical cascade controller made fault-tolerant by a :class:`FaultTolerantGap`.

    The FDI (Kalman estimate, calculated gap, residual tests, voting and
    reconfiguration; :mod:`baselines.fdi`) does not depend on the controller
    gains, but its default thresholds were calibrated on the closed loop of
    :data:`PAPER_GAINS` (:mod:`baselines.calibrate_fdi`). A design whose
    fault-free residuals are larger (e.g. a higher inner-loop gain that makes
    the voltage noisier, which the circuit residual sees) may raise false
    alarms with them: check it fault-free and, if needed, calibrate its own
    thresholds file (``python -m baselines.calibrate_fdi --controller PATH
    --out PATH``) and pass it as ``thresholds``.

    Args:
        gains: :class:`ClassicalGains`, ``"paper"``, or the path of a controller
            JSON file (:func:`baselines.controllers.load_controller` format).
        params: Plant parameters.
        dt: Control period [s].
        thresholds: See :class:`FaultTolerantGap` (``None``: the calibrated
            default file).
        **kwargs: ``isolate_flux_current``, ``suspect_exclusion``, ``b_min``,
            ``gap_clip``, ``kalman``, ``sensors``, ``r_learn``, ``r_tau``,
            ``external_isolation`` go to
            :class:`FaultTolerantGap`; the rest
            (``u_span``, ``method``, ``anti_windup``) to :class:`FTCController`.

    Raises:
        ControllerError: bad gains or unreadable controller file.
        FDIError: bad FDI configuration or thresholds.
    """
    design = gains
    if not isinstance(gains, ClassicalGains):
        if not isinstance(gains, (str, Path)):
            raise ControllerError(
                "gains must be ClassicalGains, 'paper' or a controller JSON path, got "
                f"{type(gains).__name__}"
            )
        gains = load_gains(gains)
    gs_kw = {k: kwargs.pop(k) for k in GS_KEYS if k in kwargs}
    gs = FaultTolerantGap(params, dt, thresholds=thresholds, **gs_kw)
    ctrl = FTCController(gains, params=params, dt=dt, gap_source=gs, **kwargs)
    ctrl.trained_by = f"{design_trained_by(design)}; {FDI_TRAINED_BY}"
    return ctrl


def paper_ftc(params: EMSParams | None = None, dt: float = 1e-3,
              thresholds: FDIThresholds | dict | str | Path | None = None,
              **kwargs: Any) -> FTCController:
    """The source's fault-tolerant controller: ``ftc_controller(PAPER_GAINS, ...)``.

    Args:
        params: Plant parameters.
        dt: Control period [s].
        thresholds: See :class:`FaultTolerantGap`.
        **kwargs: See :func:`ftc_controller`.
    """
    return ftc_controller(PAPER_GAINS, params, dt, thresholds, **kwargs)
