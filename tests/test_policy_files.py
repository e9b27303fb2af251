"""Policies given as Python factories: ``--policy file.py:factory`` and ``module:factory``."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from maglev_gym.errors import MaglevGymError
from maglev_gym.evaluation import make_policy
from maglev_gym.evaluation.registry import PolicyError, policy_label

SOURCE = textwrap.dedent('''
    import numpy as np

    class Hold:
        """Holds the coil voltage at a fixed offset from u_o."""
        def __init__(self, a):
            self.a = a
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            n = np.atleast_2d(observation).shape[0]
            return np.full((n, 1), self.a), state

    def make(env_params, dt):
        return Hold(0.125)

    def broken(env_params, dt):
        return 42

    def no_args():
        return Hold(0.0)

    NOT_CALLABLE = 3
''')


@pytest.fixture
def policy_file(tmp_path):
    f = tmp_path / "my_policy.py"
    f.write_text(SOURCE)
    return f


def test_file_factory_builds_the_policy(policy_file):
    pol = make_policy(f"{policy_file}:make")
    action, _ = pol.predict(np.zeros((4, 3)))
    np.testing.assert_array_equal(action, np.full((4, 1), 0.125))
    assert policy_label(f"{policy_file}:make") == "my_policy:make"


def test_module_factory_builds_the_policy(policy_file, monkeypatch):
    monkeypatch.syspath_prepend(str(policy_file.parent))
    monkeypatch.delitem(sys.modules, "my_policy", raising=False)
    pol = make_policy("my_policy:make")
    assert pol.predict(np.zeros(3))[0].tolist() == [[0.125]]
    assert policy_label("my_policy:make") == "my_policy:make"


@pytest.mark.parametrize("spec, match", [
    ("{dir}/absent.py:make", r"absent\.py' does not exist"),
    ("{file}:missing", r"has no 'missing'; its callables: \[.*'make'"),
    ("{file}:NOT_CALLABLE", r"'NOT_CALLABLE' is a int, not a callable factory"),
    ("{file}:broken", r"returned int 42, which has no callable predict"),
    ("{file}:no_args", r"calling factory\(env_params, dt\) failed"),
    ("{file}", r"needs its factory named: '.*my_policy\.py:<factory>'"),
    ("{dir}/absent.py", r"absent\.py' does not exist .*'<file.py>:<factory>'"),
    ("no_such_module_xyz:make", r"policy module 'no_such_module_xyz' cannot be imported"),
])
def test_bad_factory_specs_raise_typed_errors(policy_file, spec, match):
    spec = spec.format(file=policy_file, dir=policy_file.parent)
    with pytest.raises(PolicyError, match=match) as exc:
        make_policy(spec)
    assert isinstance(exc.value, MaglevGymError) and isinstance(exc.value, ValueError)


def test_evaluate_cli_scores_a_file_policy(policy_file, capsys):
    from maglev_gym.evaluation.evaluate import main

    res = main(["--policy", f"{policy_file}:make", "--scenario", "nominal-rough",
                "--seeds", "1"])
    assert res[0]["policy"] == "my_policy:make" and res[0]["metrics"]["n_seeds"] == 1
    # a held voltage offset loses the unstable suspension
    assert res[0]["metrics"]["survived"] == 0.0
