"""Controller tuning as a vectorised pymoo problem (docs/model.md §7, §8.1).

**Decision variables** (5, all searched on a log10 scale): ``x = log10([G_i,
t_i, G_p, k, tau])`` in :data:`baselines.controllers.GAIN_FIELDS` order, with
the bounds of :data:`CONTROLLER_BOUNDS` (natural units). The bounds bracket the
published controller by one to two decades each way:

====== ============= ============ ===================================
gain   lower         upper        published (spec eq. 19)
====== ============= ============ ===================================
G_i    1e2 V/T       1e5 V/T      1164.2
t_i    1e-4 s        1 s          0.0052
G_p    0.1 T/m       100 T/m      3.98
k      1             100          5.42 (= 0.1323 / 0.0244, a lead)
tau    1e-3 s        1 s          0.0244
====== ============= ============ ===================================

**Objectives** (3, minimised; docs/model.md §7): ``i_rms`` [A], ``zddot_rms``
[m/s^2] (both the exact stationary RMS under the rough track, discrete
Lyapunov equation) and ``u_noise_rms`` [V] (RMS control voltage due to the gap
and flux sensor noise alone, discrete Lyapunov). Non-finite values (unstable
designs) are replaced by :data:`BIG`; such designs are infeasible anyway.

**Constraints** (``G <= 0``, normalised so that ``1`` means "100 % beyond the
limit"): every limit of docs/model.md §7 (:class:`baselines.analysis.Requirements`,
evaluated through :func:`baselines.analysis.check_requirements` so that the
tuner and the report use one definition) plus closed-loop stability:

* ``stability``: ``ln(rho)/dt`` [1/s], ``rho`` the spectral radius of the
  discrete closed loop (the growth rate of its slowest-decaying mode; < 0 is
  stable);
* upper bounds ``value/limit - 1``: ``zddot_rms``, ``gap_rms``, ``gap_peak``,
  ``u_peak``, ``settling_time``, ``outer_bandwidth``;
* bands ``lo < value < hi`` as two constraints ``1 - value/lo`` and
  ``value/hi - 1``: ``phase_margin_low/high`` (35-45 deg),
  ``inner_bandwidth_low/high`` (50-100 Hz by default);
* ``u_noise_rms``: ``u_noise_rms / u_noise_max - 1``, the noise-driven voltage
  below :attr:`baselines.analysis.Requirements.u_noise_max` (25 V rms, the
  source's section VI: "the maximum level of the noise is restricted to around
  25 V rms"). Not a Table I row, but without it the tuner picks designs whose
  sensor noise alone drives the amplifier into its 300 V limit.

Each is shifted by :data:`STRICT_EPS` so that ``G <= 0`` means the strict
inequality of the paper's Table I (``check_requirements`` is strict), and clipped at
:data:`CAP` (non-finite, e.g. an unstable design's RMS or a loop without a
crossover, also becomes ``CAP``), so that pymoo's summed constraint violation
stays informative for unstable designs. **pymoo's constraint handling replaces
the source's (dynamically updated) penalty functions**: NSGA-II's
constrained-domination (feasible beats infeasible, infeasible ranked by total
violation, feasible by Pareto rank and crowding) needs no penalty weights.

**Figures** are those of the controller as it runs: the plant ZOH-discretised
at the env's control period ``dt`` and the very discrete controller
(:func:`baselines.controllers.discrete_coefficients`, Tustin by default),
all through :func:`baselines.analysis.figures_batch` (exact Lyapunov RMS,
frequency responses for margins and crossovers, a batched time simulation of
the gradient response), for the whole population in one call.

**Requirement presets** (:data:`REQUIREMENT_PRESETS`): ``"spec"`` (default)
constrains everything above, the 25 V noise bound included, with the bounds
as the paper states them; ``"no-inner-bandwidth"`` drops the inner-bandwidth
pair from the constraints (the one requirement the published controller
misses: its inner crossover is about 17.6 Hz) but still computes and reports
it; ``"no-noise-bound"`` drops the 25 V noise bound (the default before it
was added: its designs saturate the amplifier on the env with sensor noise).
:data:`PRESET_FALLBACK` names the preset the command line falls back to when
a preset has no feasible design (``"spec"`` -> ``"no-inner-bandwidth"``: the
two bounds cannot be met together, see ``python -m baselines.tune tradeoff``).
No bound is ever loosened silently: the preset, the fallback and the
:class:`~baselines.analysis.Requirements` used are written into every output.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymoo.core.problem import Problem

from baselines import analysis as an
from baselines.analysis.requirements import check_noise_voltage
from baselines.controllers import DISCRETISATIONS, GAIN_FIELDS, PAPER_GAINS, ClassicalGains
from maglev_gym.errors import MaglevGymError
from maglev_gym.params import EMSParams
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec

__all__ = [
    "TuningError",
    "BIG",
    "CAP",
    "STRICT_EPS",
    "CONTROLLER_BOUNDS",
    "CONTROLLER_OBJECTIVES",
    "CONSTRAINT_NAMES",
    "REQUIREMENT_PRESETS",
    "PRESET_FALLBACK",
    "preset_omit",
    "constraint_values",
    "ControllerProblem",
    "published_row",
    "requirement_table",
]

BIG = 1e6
"""Stand-in for non-finite objective values (unstable designs)."""

CAP = 10.0
"""Upper clip of each normalised constraint value (and the value of a non-finite one)."""

STRICT_EPS = 1e-9
"""Added to every constraint so that ``G <= 0`` is Table I's strict inequality."""

CONTROLLER_BOUNDS: dict[str, tuple[float, float]] = {
    "G_i": (1e2, 1e5),
    "t_i": (1e-4, 1.0),
    "G_p": (0.1, 100.0),
    "k": (1.0, 100.0),
    "tau": (1e-3, 1.0),
}
"""Search bounds of each gain in natural units (searched as log10); see module docstring."""

CONTROLLER_OBJECTIVES: tuple[str, ...] = ("i_rms", "zddot_rms", "u_noise_rms")
"""Objectives, all minimised (docs/model.md §7: phi_1, phi_2, phi_3)."""

CONSTRAINT_NAMES: tuple[str, ...] = (
    "stability",
    "zddot_rms",
    "gap_rms",
    "gap_peak",
    "u_peak",
    "settling_time",
    "phase_margin_low",
    "phase_margin_high",
    "inner_bandwidth_low",
    "inner_bandwidth_high",
    "outer_bandwidth",
    "u_noise_rms",
)
"""All constraint names, in column order of :func:`constraint_values`."""

REQUIREMENT_PRESETS: dict[str, tuple[str, ...]] = {
    "spec": (),
    "no-inner-bandwidth": ("inner_bandwidth_low", "inner_bandwidth_high"),
    "no-noise-bound": ("u_noise_rms",),
}
"""Preset name -> constraint names left out of the optimisation (still reported)."""

PRESET_FALLBACK: dict[str, str] = {"spec": "no-inner-bandwidth"}
"""Preset -> the preset the command line tunes with when the first has no feasible
design (the missed bound is then reported, never dropped silently)."""


class TuningError(MaglevGymError, ValueError):
    """Bad tuning configuration (bounds, preset, budget, checkpoint or output)."""


def check_bounds(bounds: Any, fields: Sequence[str]) -> dict[str, tuple[float, float]]:
    """Validated ``{field: (lo, hi)}`` search bounds (positive: the variables are log10).

    Raises:
        TuningError: keys other than ``fields``, or a pair that is not ``0 < lo < hi``.
    """
    b = dict(bounds)
    if sorted(b) != sorted(fields):
        raise TuningError(f"bounds must have exactly the keys {list(fields)}, got {sorted(b)}")
    for name, (lo, hi) in b.items():
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
            raise TuningError(f"bounds[{name!r}] = ({lo!r}, {hi!r}) must satisfy 0 < lo < hi")
    return {n: (float(b[n][0]), float(b[n][1])) for n in fields}


def preset_omit(preset: str) -> tuple[str, ...]:
    """Constraint names a requirement preset leaves out.

    Raises:
        TuningError: unknown preset.
    """
    if preset not in REQUIREMENT_PRESETS:
        raise TuningError(f"requirement preset {preset!r} unknown; allowed: "
                          f"{tuple(REQUIREMENT_PRESETS)}")
    return REQUIREMENT_PRESETS[preset]


def _finite(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return np.where(np.isfinite(v), v, np.inf)


def constraint_values(figures: dict[str, Any], requirements: an.Requirements, dt: float
                      ) -> np.ndarray:
    """Normalised constraint values ``G`` (P, 12) in :data:`CONSTRAINT_NAMES` order.

    Args:
        figures: Batched figures from :func:`baselines.analysis.figures_batch`
            plus ``"spectral_radius"`` (P,) of the discrete closed loop.
        requirements: The limits.
        dt: Control period [s] (scales the stability constraint to 1/s).

    Returns:
        ``G`` with ``G <= 0`` where the requirement is (strictly) met, clipped
        at :data:`CAP`; non-finite values become :data:`CAP`.
    """
    req = an.check_requirements(figures, requirements)
    cols: list[np.ndarray] = []
    rho = np.asarray(figures["spectral_radius"], dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        cols.append(np.log(rho) / dt)
        for name in ("zddot_rms", "gap_rms", "gap_peak", "u_peak", "settling_time"):
            v, lim, _ = req[name]
            cols.append(_finite(v) / lim - 1.0)
        for name in ("phase_margin", "inner_bandwidth"):
            v, (lo, hi), _ = req[name]
            v = np.asarray(v, dtype=float)
            # a missing crossover (nan) or no crossing (inf) violates both sides
            low = np.where(np.isfinite(v), 1.0 - v / lo, np.inf)
            high = np.where(np.isfinite(v), v / hi - 1.0, np.inf)
            cols += [low, high]
        v, lim, _ = req["outer_bandwidth"]
        cols.append(_finite(v) / lim - 1.0)
        v, lim, _ = check_noise_voltage(figures["u_noise_rms"], requirements)
        cols.append(_finite(v) / lim - 1.0)
    G = np.stack([np.atleast_1d(c) for c in cols], axis=1) + STRICT_EPS
    G = np.where(np.isfinite(G), G, CAP)
    return np.minimum(G, CAP)


@dataclass(frozen=True)
class _Config:
    dt: float
    method: str
    preset: str
    inner_hold: str
    n_freq: int


class ControllerProblem(Problem):
    """NSGA-II problem over the cascade controller's gains (module docstring).

    The whole population is evaluated in one :meth:`_evaluate` call
    (``elementwise=False``).

    Args:
        params: Plant parameters.
        dt: Control period [s] (the env's ``dt``).
        method: Controller discretisation (``"tustin"`` or ``"zoh"``).
        requirements: Limits (default: docs/model.md §7).
        preset: Requirement preset, :data:`REQUIREMENT_PRESETS`.
        inner_hold: How the inner loop is broken for its bandwidth
            (:func:`baselines.analysis.margins_batch`).
        sensors: Sensor noise for ``u_noise_rms`` (default the env's).
        stochastic_track: Rough track (default docs/model.md §5).
        deterministic_track: Gradient transition (default docs/model.md §5).
        bounds: Gain bounds in natural units (default :data:`CONTROLLER_BOUNDS`).
        n_freq: Frequency grid points for the margins.

    Raises:
        TuningError: bad ``dt``, ``method``, ``preset``, ``inner_hold`` or bounds.
    """

    def __init__(
        self,
        params: EMSParams | None = None,
        dt: float = 1e-3,
        method: str = "tustin",
        requirements: an.Requirements | None = None,
        preset: str = "spec",
        inner_hold: str = "open",
        sensors: SensorSpec | None = None,
        stochastic_track: TrackSpec = an.DEFAULT_STOCHASTIC_TRACK,
        deterministic_track: TrackSpec = an.DEFAULT_DETERMINISTIC_TRACK,
        bounds: dict[str, tuple[float, float]] | None = None,
        n_freq: int = 600,
    ) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise TuningError(f"dt = {dt!r} s must be finite and > 0")
        if method not in DISCRETISATIONS:
            raise TuningError(f"method {method!r} unknown; allowed: {DISCRETISATIONS}")
        if inner_hold not in an.INNER_HOLDS:
            raise TuningError(f"inner_hold {inner_hold!r} unknown; allowed: {an.INNER_HOLDS}")
        if not (isinstance(n_freq, int) and n_freq >= 50):
            raise TuningError(f"n_freq = {n_freq!r} must be an integer >= 50")
        self.omit = preset_omit(preset)
        self.var_bounds = check_bounds(CONTROLLER_BOUNDS if bounds is None else bounds,
                                       GAIN_FIELDS)
        self.params = params or EMSParams()
        self.requirements = requirements or an.Requirements()
        self.sensors = sensors or SensorSpec()
        self.stochastic_track = stochastic_track
        self.deterministic_track = deterministic_track
        self.config = _Config(float(dt), method, preset, inner_hold, int(n_freq))
        self.active = np.array([n not in self.omit for n in CONSTRAINT_NAMES])
        xl = np.log10([self.var_bounds[n][0] for n in GAIN_FIELDS])
        xu = np.log10([self.var_bounds[n][1] for n in GAIN_FIELDS])
        super().__init__(n_var=5, n_obj=len(CONTROLLER_OBJECTIVES),
                         n_ieq_constr=int(self.active.sum()), xl=xl, xu=xu)

    # ------------------------------------------------------------ conversions
    @staticmethod
    def gains_from_x(x: Any) -> np.ndarray:
        """Gains ``(P, 5)`` from decision vectors ``log10(gains)`` ``(P, 5)`` or ``(5,)``."""
        return 10.0 ** np.atleast_2d(np.asarray(x, dtype=float))

    @staticmethod
    def x_from_gains(gains: Any) -> np.ndarray:
        """Decision vectors ``(P, 5)`` from gains (ClassicalGains or array)."""
        if isinstance(gains, ClassicalGains):
            gains = gains.as_array()
        return np.log10(np.atleast_2d(np.asarray(gains, dtype=float)))

    @property
    def active_constraints(self) -> tuple[str, ...]:
        """Names of the constraints in ``G`` (preset applied), column order."""
        return tuple(n for n, a in zip(CONSTRAINT_NAMES, self.active, strict=True) if a)

    def describe(self) -> dict[str, Any]:
        """Plain-dict description of the problem (written to outputs, checked on resume)."""
        return {
            "kind": "controller",
            "dt": self.config.dt,
            "method": self.config.method,
            "preset": self.config.preset,
            "inner_hold": self.config.inner_hold,
            "n_freq": self.config.n_freq,
            "requirements": self.requirements.to_dict(),
            "bounds": {n: list(v) for n, v in self.var_bounds.items()},
            "variables": [f"log10({n})" for n in GAIN_FIELDS],
            "objectives": list(CONTROLLER_OBJECTIVES),
            "constraints": list(self.active_constraints),
            "omitted_constraints": list(self.omit),
            "sensors": self.sensors.to_dict(),
            "stochastic_track": self.stochastic_track.to_dict(),
            "deterministic_track": self.deterministic_track.to_dict(),
            "params": self.params.to_dict(),
        }

    # -------------------------------------------------------------- figures
    def figures(self, x: Any) -> dict[str, np.ndarray]:
        """All discrete-time figures of decision vectors ``x`` ``(P, 5)`` (batched).

        Returns:
            :func:`baselines.analysis.figures_batch`'s dict plus
            ``spectral_radius`` (P,) and ``G_all`` (P, 12), every constraint
            (also the omitted ones) in :data:`CONSTRAINT_NAMES` order.
        """
        g = self.gains_from_x(x)
        c = self.config
        figs = an.figures_batch(g, self.params, c.dt, c.method, self.stochastic_track,
                                self.deterministic_track, self.sensors, c.inner_hold,
                                True, c.n_freq)
        ev, _ = an.poles_batch(g, self.params, c.dt, "discrete", c.method)
        figs["spectral_radius"] = np.abs(ev).max(axis=1)
        figs["G_all"] = constraint_values(figs, self.requirements, c.dt)
        return figs

    def objectives(self, figs: dict[str, np.ndarray]) -> np.ndarray:
        """Objective matrix ``F`` (P, 3) from :meth:`figures` (non-finite -> :data:`BIG`)."""
        F = np.stack([np.asarray(figs[k], dtype=float) for k in CONTROLLER_OBJECTIVES], axis=1)
        return np.where(np.isfinite(F), np.minimum(F, BIG), BIG)

    def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
        figs = self.figures(x)
        out["F"] = self.objectives(figs)
        out["G"] = figs["G_all"][:, self.active]

    # ------------------------------------------------------------- reporting
    def rows(self, x: Any) -> list[dict[str, Any]]:
        """One flat dict per design: gains, objectives, figures, constraints, verdicts."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        figs = self.figures(x)
        req = an.check_requirements(figs, self.requirements)
        noise_met = np.atleast_1d(check_noise_voltage(figs["u_noise_rms"], self.requirements)[2])
        g = self.gains_from_x(x)
        out = []
        scalar_keys = [k for k, v in figs.items() if k != "G_all" and np.ndim(v) == 1]
        for p in range(x.shape[0]):
            row: dict[str, Any] = {n: float(g[p, j]) for j, n in enumerate(GAIN_FIELDS)}
            for k in scalar_keys:
                v = figs[k][p]
                row[k] = bool(v) if isinstance(v, (bool, np.bool_)) else float(v)
            for j, n in enumerate(CONSTRAINT_NAMES):
                row[f"G_{n}"] = float(figs["G_all"][p, j])
            cv_active = np.maximum(figs["G_all"][p, self.active], 0.0).sum()
            row["cv"] = float(cv_active)
            row["feasible"] = bool(cv_active <= 0.0)
            met_all = bool(figs["stable"][p])
            for name, (_, _, met) in req.items():
                m = bool(np.asarray(met)[p])
                row[f"met_{name}"] = m
                met_all &= m
            m = bool(np.asarray(noise_met)[p])
            row["met_u_noise_rms"] = m
            row["meets_spec"] = met_all and m
            out.append(row)
        return out


def published_row(problem: ControllerProblem, gains: ClassicalGains = PAPER_GAINS
                  ) -> dict[str, Any]:
    """:meth:`ControllerProblem.rows` of one design (default: the published controller)."""
    return problem.rows(problem.x_from_gains(gains))[0]


def requirement_table(row: dict[str, Any], requirements: an.Requirements,
                      names: Sequence[str] | None = None) -> dict[str, dict[str, Any]]:
    """``{requirement: {"value", "limit", "met"}}`` of one :meth:`ControllerProblem.rows` row."""
    figs = {k: np.array([v]) for k, v in row.items() if isinstance(v, float)}
    res = an.check_requirements(figs, requirements)
    table = {}
    for name, (v, lim, met) in res.items():
        if names is not None and name not in names:
            continue
        table[name] = {"value": float(np.asarray(v).reshape(-1)[0]),
                       "limit": list(lim) if isinstance(lim, tuple) else lim,
                       "met": bool(np.asarray(met).reshape(-1)[0])}
    if names is None or "u_noise_rms" in names:
        v, lim, met = check_noise_voltage(row["u_noise_rms"], requirements)
        table["u_noise_rms"] = {"value": float(v), "limit": lim, "met": bool(met)}
    table["stability"] = {"value": row["spectral_radius"], "limit": 1.0,
                          "met": bool(row["stable"])}
    return table
