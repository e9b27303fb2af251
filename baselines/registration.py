"""The classical baseline's entries in the benchmark's policy registry.

Called through the ``maglev_gym.policies`` entry point (``pyproject.toml``):

* ``"paper"``: the source's classical controller
  (:func:`baselines.controllers.load_controller`);
* ``"paper-ftc"``: the same with the fault-tolerant gap of :mod:`baselines.fdi`
  (analytic redundancy + Kalman + voting);
* ``"paper-i"``: the payload-capable variant, the cascade with integral action
  on the gap, NSGA-II-tuned (:mod:`baselines.integral`,
  ``baselines/data/paper_i.json``); ``"paper-i-ftc"``: the same with the same
  fault-tolerant gap as ``paper-ftc``;
* scheme ``"ftc:<controller>[@<thresholds>]"``: any classical controller
  (``paper`` or a controller JSON file, e.g.
  ``ftc:results/tune-controller/selected.json``) fed by the fault-tolerant gap,
  with the default FDI thresholds or a thresholds file of that design's own
  (``python -m baselines.calibrate_fdi --controller <controller> --out
  <thresholds JSON>``); label ``ftc:<controller stem>[@<thresholds stem>]``;
* references (``reference=True``: listed apart, never ranked) ``"oracle-ftc"`` and
  ``"oracle-i-ftc"``: ``paper-ftc`` / ``paper-i-ftc`` whose isolated set is the
  ground truth, each faulty sensor isolated at its onset
  (:mod:`baselines.fdi.oracle`); schemes ``"oracle-ftc:<delay ms>"`` and
  ``"oracle-i-ftc:<delay ms>"``: isolated that many milliseconds after the onset;
* ``"cusum-ftc"``: ``paper-ftc`` isolated by Page's CUSUM tests on the same residuals
  (:mod:`baselines.fdi.cusum`, the shipped val-tuned ``baselines/data/cusum_ftc.json``);
  scheme ``"cusum-ftc:<parameter JSON>"``: the same with another parameter file
  (``python -m training.fdi tune-cusum --out <file>``);
* files ``*.json``: a controller JSON file (an integral one, with ``"G_I"``, gives
  the integral controller; so does ``ftc:<integral JSON>``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from maglev_gym.evaluation import (
    PolicyError,
    register_loader,
    register_policy,
    register_scheme,
)

__all__ = ["register", "FTC_SCHEME", "FTC_USAGE", "ORACLES", "CUSUM_SCHEME", "CUSUM_USAGE"]

FTC_SCHEME = "ftc"
FTC_USAGE = "ftc:<controller JSON or paper>[@<thresholds JSON>]"
CUSUM_SCHEME = "cusum-ftc"
CUSUM_USAGE = "cusum-ftc:<CUSUM parameter JSON (python -m training.fdi tune-cusum)>"
ORACLES = ("oracle-ftc", "oracle-i-ftc")
"""Reference names (and schemes ``<name>:<delay ms>``)."""


def _paper(env_params: Any = None, dt: float = 1e-3):
    from baselines.controllers import load_controller

    return load_controller("paper", params=env_params, dt=dt)


def _paper_ftc(env_params: Any = None, dt: float = 1e-3):
    from baselines.fdi import paper_ftc

    return paper_ftc(env_params, dt)


def _cusum_ftc(env_params: Any = None, dt: float = 1e-3):
    from baselines.fdi.cusum import cusum_ftc

    return cusum_ftc(env_params, dt)


def _cusum_file(rest: str, env_params: Any = None, dt: float = 1e-3):
    from baselines.fdi.cusum import CusumError, cusum_ftc

    if not Path(rest).is_file():
        raise PolicyError(f"policy 'cusum-ftc:{rest}': parameter file {rest!r} does not exist "
                          f"(expected {CUSUM_USAGE!r})")
    try:
        return cusum_ftc(env_params, dt, params=rest)
    except CusumError as exc:
        raise PolicyError(f"policy 'cusum-ftc:{rest}': {exc}") from exc


def _paper_i(env_params: Any = None, dt: float = 1e-3):
    from baselines.integral import integral_controller

    return integral_controller("paper-i", params=env_params, dt=dt)


def _paper_i_ftc(env_params: Any = None, dt: float = 1e-3):
    from baselines.integral import integral_ftc_controller

    return integral_ftc_controller("paper-i", params=env_params, dt=dt)


def _oracle(integral: bool):
    def factory(env_params: Any = None, dt: float = 1e-3):
        from baselines.fdi.oracle import oracle_ftc, oracle_i_ftc

        return (oracle_i_ftc if integral else oracle_ftc)(env_params, dt)

    return factory


def _oracle_delayed(integral: bool):
    name = ORACLES[int(integral)]

    def factory(rest: str, env_params: Any = None, dt: float = 1e-3):
        from baselines.fdi.oracle import oracle_ftc, oracle_i_ftc, parse_delay_ms

        delay = parse_delay_ms(rest, name)
        return (oracle_i_ftc if integral else oracle_ftc)(env_params, dt, delay)

    return factory


def _split_ftc(rest: str) -> tuple[str, str | None]:
    ctrl, sep, th = rest.partition("@")
    if not ctrl.strip() or (sep and not th.strip()):
        raise PolicyError(f"policy 'ftc:{rest}': expected {FTC_USAGE!r}")
    return ctrl, (th if sep else None)


def _ftc(rest: str, env_params: Any = None, dt: float = 1e-3):
    from baselines.fdi import ftc_controller

    ctrl, th = _split_ftc(rest)
    if ctrl.lower() != "paper" and not Path(ctrl).is_file():
        raise PolicyError(f"policy 'ftc:{rest}': controller file {ctrl!r} does not exist")
    if th is not None and not Path(th).is_file():
        raise PolicyError(f"policy 'ftc:{rest}': thresholds file {th!r} does not exist")
    from baselines.integral import integral_ftc_controller, is_integral_file

    if ctrl.lower() != "paper" and is_integral_file(ctrl):
        return integral_ftc_controller(ctrl, params=env_params, dt=dt, thresholds=th)
    return ftc_controller(ctrl, params=env_params, dt=dt, thresholds=th)


def _ftc_label(rest: str) -> str:
    try:
        ctrl, th = _split_ftc(rest)
    except PolicyError:
        return f"ftc:{rest}"
    label = "ftc:" + (ctrl if ctrl.lower() == "paper" else Path(ctrl).stem)
    return label if th is None else f"{label}@{Path(th).stem}"


def _json_file(path: Path, env_params: Any = None, dt: float = 1e-3):
    from baselines.controllers import load_controller
    from baselines.integral import integral_controller, is_integral_file

    if is_integral_file(path):
        return integral_controller(path, params=env_params, dt=dt)
    return load_controller(path, params=env_params, dt=dt)


def register() -> None:
    """Register ``paper``, ``paper-ftc``, ``paper-i``, ``paper-i-ftc``, the ``ftc:`` scheme,
    ``cusum-ftc`` (and its ``cusum-ftc:<file>`` scheme),
    the references ``oracle-ftc``, ``oracle-i-ftc`` (and their ``:<delay ms>`` schemes)
    and ``*.json`` files."""
    register_policy("paper", _paper)
    register_policy("paper-ftc", _paper_ftc)
    register_policy("paper-i", _paper_i)
    register_policy("paper-i-ftc", _paper_i_ftc)
    register_scheme(FTC_SCHEME, _ftc, label=_ftc_label, usage=FTC_USAGE)
    register_policy("cusum-ftc", _cusum_ftc)
    register_scheme(CUSUM_SCHEME, _cusum_file, label=lambda rest: f"cusum-ftc:{Path(rest).stem}",
                    usage=CUSUM_USAGE)
    for name in ORACLES:
        register_policy(name, _ORACLE_FACTORIES[name], reference=True)
        register_scheme(name, _ORACLE_DELAYED[name], usage=f"{name}:<delay ms>",
                        reference=True)
    register_loader(".json", _json_file)


_ORACLE_FACTORIES = {name: _oracle(bool(i)) for i, name in enumerate(ORACLES)}
_ORACLE_DELAYED = {name: _oracle_delayed(bool(i)) for i, name in enumerate(ORACLES)}
