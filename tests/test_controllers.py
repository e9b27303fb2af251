"""Tests of baselines.controllers: gains, discretisation, the Policy implementation."""

from __future__ import annotations

import json
import time

import control
import numpy as np
import pytest
from tolerances import LINALG_RTOL, norm_atol

from baselines.controllers import (
    PAPER_GAINS,
    ClassicalController,
    ClassicalGains,
    ControllerError,
    GapSource,
    Policy,
    as_gains_array,
    discrete_coefficients,
    load_controller,
    pa_tf,
    pi_tf,
)
from maglev_gym.params import EMSParams

P = EMSParams()
OBS0 = np.array([P.G_o, P.B_o, P.I_o])


def test_paper_gains_match_eq19():
    g = PAPER_GAINS
    assert g.G_p == 3.98 and g.tau == 0.0244
    assert g.k * g.tau == pytest.approx(0.1323)
    assert g.G_i == 1164.2 and g.t_i == 0.0052


@pytest.mark.parametrize("field", ["G_i", "t_i", "G_p", "k", "tau"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_gains_validation(field, bad):
    d = PAPER_GAINS.to_dict()
    d[field] = bad
    with pytest.raises(ControllerError, match=field):
        ClassicalGains(**d)


def test_gains_roundtrip_dict_json_array():
    g = PAPER_GAINS
    assert ClassicalGains.from_dict(g.to_dict()) == g
    assert ClassicalGains.from_json(g.to_json()) == g
    assert ClassicalGains.from_array(g.as_array()) == g
    with pytest.raises(ControllerError, match="unknown"):
        ClassicalGains.from_dict({**g.to_dict(), "extra": 1.0})
    with pytest.raises(ControllerError, match="missing"):
        ClassicalGains.from_dict({"G_i": 1.0})


def test_as_gains_array_shapes_and_errors():
    assert as_gains_array(PAPER_GAINS).shape == (1, 5)
    assert as_gains_array([PAPER_GAINS, PAPER_GAINS]).shape == (2, 5)
    assert as_gains_array(np.ones((7, 5))).shape == (7, 5)
    with pytest.raises(ControllerError, match="shape"):
        as_gains_array(np.ones((3, 4)))
    with pytest.raises(ControllerError, match="tau"):
        as_gains_array([1, 1, 1, 1, -1.0])


@pytest.mark.parametrize("method", ["tustin", "zoh"])
def test_discrete_coefficients_match_control_c2d(method):
    dt = 1e-3
    c = discrete_coefficients(PAPER_GAINS, dt, method)
    z = np.exp(1j * np.array([1.0, 30.0, 300.0, 3000.0]) * dt)
    pa = c["a_C"][0] * c["a_B"][0] / (z - c["a_A"][0]) + c["a_D"][0]
    pi = c["p_C"][0] * c["p_B"][0] / (z - c["p_A"][0]) + c["p_D"][0]
    np.testing.assert_allclose(pa, pa_tf(PAPER_GAINS, dt, method)(z), rtol=LINALG_RTOL)
    np.testing.assert_allclose(pi, pi_tf(PAPER_GAINS, dt, method)(z), rtol=LINALG_RTOL)


def test_bad_configuration_errors():
    with pytest.raises(ControllerError, match="dt"):
        ClassicalController(dt=0.0)
    with pytest.raises(ControllerError, match="discretisation"):
        discrete_coefficients(PAPER_GAINS, 1e-3, "euler")
    with pytest.raises(ControllerError, match="anti_windup"):
        ClassicalController(anti_windup="magic")
    with pytest.raises(ControllerError, match="observation"):
        ClassicalController().predict(np.zeros((2, 2, 3)))


def test_policy_protocol_and_shapes():
    c = ClassicalController()
    assert isinstance(c, Policy)
    a, s = c.predict(OBS0)
    assert a.shape == (1,) and s.shape == (1, 3)
    assert a[0] == 0.0  # at the operating point the voltage is u_o
    a, s = c.predict(np.tile(OBS0, (4, 1)), c.initial_state(4))
    assert a.shape == (4, 1) and s.shape == (4, 3)
    big = OBS0 + np.array([0.03, 0.0, 0.0])
    a, _ = c.predict(big)
    assert a[0] == 1.0  # clipped


def test_matches_linear_discrete_controller():
    """Unsaturated response equals control.c2d's cascade (Tustin) on the same inputs."""
    dt = 1e-3
    n = 300
    rng = np.random.default_rng(1)
    g = 2e-5 * rng.standard_normal(n)
    b = 2e-3 * rng.standard_normal(n)
    c = ClassicalController(dt=dt)
    acts = []
    state = c.initial_state(1)
    for k in range(n):
        a, state = c.predict(np.array([[P.G_o + g[k], P.B_o + b[k], P.I_o]]), state)
        acts.append(a[0, 0])
    u = 300.0 * np.array(acts)
    assert np.abs(u).max() < 300
    pa, pi = pa_tf(PAPER_GAINS, dt), pi_tf(PAPER_GAINS, dt)
    e = control.forced_response(pa, np.arange(n) * dt, g).outputs - b
    ref = control.forced_response(pi, np.arange(n) * dt, e).outputs
    np.testing.assert_allclose(u, ref, rtol=LINALG_RTOL, atol=norm_atol(ref))


def test_batched_equals_single_and_episode_start():
    rng = np.random.default_rng(2)
    obs = OBS0 + rng.normal(0, [2e-4, 5e-3, 0.1], (50, 3, 3))
    c = ClassicalController()
    s = c.initial_state(3)
    ab = []
    for k in range(50):
        a, s = c.predict(obs[k], s)
        ab.append(a[:, 0])
    ab = np.array(ab)
    for j in range(3):
        c1 = ClassicalController()
        a1 = [c1.predict(obs[k, j])[0][0] for k in range(50)]
        np.testing.assert_allclose(ab[:, j], a1, rtol=0, atol=1e-15)
    s2 = s.copy()
    a, s3 = c.predict(obs[0], s2, episode_start=np.array([True, False, False]))
    a_fresh, _ = ClassicalController().predict(obs[0, 0])
    assert a[0, 0] == a_fresh[0]
    assert np.array_equal(s2, s)  # input state not modified


def test_stored_state_and_reset():
    c = ClassicalController()
    obs = OBS0 + np.array([5e-4, 0.0, 0.0])
    a1, _ = c.predict(obs)
    a2, _ = c.predict(obs)
    assert a2[0] != a1[0]  # integrator and lead state evolve
    c.reset()
    a3, _ = c.predict(obs)
    assert a3[0] == a1[0]


def test_anti_windup_limits_integrator():
    """A failed gap sensor (reads 0 m) saturates the action; clamping freezes the PI."""
    obs = np.array([0.0, P.B_o, P.I_o])
    states = {}
    for aw in ("clamp", "none"):
        c = ClassicalController(anti_windup=aw)
        for _ in range(500):
            a, s = c.predict(obs)
        assert a[0] == -1.0
        states[aw] = s[0, 1]
    assert abs(states["clamp"]) < 0.05 * abs(states["none"])


def test_gap_source_hook():
    class Fixed:
        n_states = 1

        def initial_state(self, n_envs):
            return np.zeros((n_envs, 1))

        def __call__(self, obs, u_prev, state):
            return np.full(obs.shape[0], P.G_o), state + 1

    src = Fixed()
    assert isinstance(src, GapSource)
    c = ClassicalController(gap_source=src)
    a, s = c.predict(OBS0 + np.array([0.005, 0.0, 0.0]))  # gap reading ignored
    assert a[0] == 0.0 and s.shape == (1, 4) and s[0, 3] == 1.0
    assert s[0, 2] == P.u_o


def test_amplifier_limits_respected():
    c = ClassicalController(params=P.replace(u_max=150.0))
    a, s = c.predict(OBS0 + np.array([0.01, 0.0, 0.0]))
    assert a[0] == pytest.approx(50.0 / 300.0)
    assert s[0, 2] == pytest.approx(150.0)


def test_load_controller(tmp_path):
    assert load_controller("paper").gains == PAPER_GAINS
    f = tmp_path / "c.json"
    g = ClassicalGains(1000.0, 0.01, 4.0, 5.0, 0.02)
    f.write_text(json.dumps({"gains": g.to_dict(), "note": "x"}))
    assert load_controller(f, dt=2e-3).gains == g
    with pytest.raises(ControllerError, match="neither a known name"):
        load_controller("nonexistent-controller")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ControllerError, match="not valid JSON"):
        load_controller(bad)
    bad.write_text(json.dumps({"gains": {"G_i": 1}}))
    with pytest.raises(ControllerError, match="missing"):
        load_controller(bad)


def test_predict_is_fast():
    c = ClassicalController()
    c.predict(OBS0)
    n = 2000
    t = time.perf_counter()
    for _ in range(n):
        c.predict(OBS0)
    assert (time.perf_counter() - t) / n < 50e-6
