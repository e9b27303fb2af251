"""One error hierarchy: every project error derives from ``MaglevGymError``.

The walk imports every module of ``maglev_gym``, ``baselines`` and ``training``
and checks each exception class defined there; the behavioural tests raise one
typical bad input per package and catch it as ``MaglevGymError`` (and as its
builtin base, which every class keeps).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import gymnasium as gym
import numpy as np
import pytest

from maglev_gym.errors import MaglevGymError

PACKAGES = ("maglev_gym", "baselines", "training")


def _modules():
    for pkg in PACKAGES:
        root = importlib.import_module(pkg)
        yield root
        for info in pkgutil.walk_packages(root.__path__, pkg + "."):
            if info.name.endswith("__main__"):
                continue  # running it would start a CLI
            yield importlib.import_module(info.name)


def _project_exceptions():
    found = {}
    for mod in _modules():
        for name, obj in vars(mod).items():
            if inspect.isclass(obj) and issubclass(obj, BaseException) \
                    and obj.__module__ == mod.__name__:
                found[f"{mod.__name__}.{name}"] = obj
    return found


def test_every_project_exception_derives_from_maglev_gym_error():
    found = _project_exceptions()
    assert len(found) >= 25  # the walk really found the project's classes
    assert "baselines.gains.ControllerError" in found
    assert "training.rl.train.TrainError" in found
    orphans = sorted(k for k, cls in found.items() if not issubclass(cls, MaglevGymError))
    assert orphans == []
    # each concrete class keeps a builtin base besides MaglevGymError
    bare = sorted(k for k, cls in found.items()
                  if cls is not MaglevGymError and not issubclass(cls, (ValueError, TypeError,
                                                                         RuntimeError, KeyError,
                                                                         OSError)))
    assert bare == []


def test_bad_env_input_is_a_maglev_gym_error():
    env = gym.make("MaglevEMS-v0")
    env.reset(seed=0)
    with pytest.raises(MaglevGymError, match="action"):
        env.step(np.array([np.nan], dtype=np.float32))
    env.close()
    from maglev_gym.scenarios import get_scenario
    with pytest.raises(MaglevGymError, match="no-such-scenario"):
        get_scenario("no-such-scenario")


def test_bad_protocol_input_is_a_maglev_gym_error():
    from maglev_gym.evaluation.interfaces import as_diagnosis
    from maglev_gym.evaluation.registry import make_policy

    with pytest.raises(MaglevGymError, match="no-such-policy"):
        make_policy("no-such-policy")
    with pytest.raises(MaglevGymError) as info:
        as_diagnosis("alarm", 1)
    assert isinstance(info.value, TypeError)


def test_bad_baseline_input_is_a_maglev_gym_error():
    from baselines.controllers import ClassicalController

    with pytest.raises(MaglevGymError, match="dt") as info:
        ClassicalController(dt=0.0)
    assert isinstance(info.value, ValueError)


def test_bad_training_input_is_a_maglev_gym_error():
    from training.fdi.decision import DecisionRule
    from training.rl.train import parse_args

    with pytest.raises(MaglevGymError, match="threshold = 2.0"):
        DecisionRule(threshold=2.0)
    with pytest.raises(MaglevGymError, match="seed"):
        parse_args(["--seed", "-1"])
