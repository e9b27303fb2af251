"""Implausible inputs are typed errors at construction and at reset, naming the value and
the allowed range (docs/model.md, section 10); inputs at the bounds run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maglev_gym.env import MaglevEMSEnv
from maglev_gym.errors import MaglevGymError
from maglev_gym.options import VELOCITY_MAX, InitialStateError
from maglev_gym.params import EMSParams
from maglev_gym.sensors import NOISE_RANGE_FRACTION, SensorError, SensorSpec
from maglev_gym.track import GRADIENT_MAX, ROUGHNESS_MAX, SPEED_MAX, TrackError
from maglev_gym.vector_env import MaglevEMSVectorEnv

P = EMSParams()
U_SPAN = 300.0
I_LO, I_HI = (P.u_o - U_SPAN) / P.R_eff, (P.u_o + U_SPAN) / P.R_eff  # -20 A, 40 A

BAD = [  # (option key, value, error, words the message must hold)
    ("track", {"mode": "stochastic", "roughness": 1e9}, TrackError, ["1000000000.0", "1e-05"]),
    ("track", {"mode": "stochastic", "roughness": 2 * ROUGHNESS_MAX}, TrackError, ["1e-05"]),
    ("track", {"speed": 1e4}, TrackError, ["10000.0", "200"]),
    ("track", {"mode": "deterministic", "gradient": -0.5}, TrackError, ["-0.5", "0.2"]),
    ("sensors", {"gap_noise": 1e9}, SensorError, ["1000000000.0", "0.007"]),
    ("sensors", {"current_noise": 25.0}, SensorError, ["25.0", "20"]),
    ("initial_state", {"current": -1e9}, InitialStateError, ["-1000000000.0", "-20", "40"]),
    ("initial_state", {"current": 40.5}, InitialStateError, ["40.5", "-20 .. 40 A"]),
    ("initial_state", {"velocity": 1e9}, InitialStateError, ["1000000000.0", "10 m/s"]),
    ("initial_state", {"velocity": -10.5}, InitialStateError, ["-10.5", "-10 .. 10"]),
]


@pytest.mark.parametrize(("key", "value", "err", "words"), BAD,
                         ids=[f"{b[0]}-{next(iter(b[1].items()))}" for b in BAD])
def test_implausible_input_is_refused_at_reset_and_construction(key, value, err, words):
    env = MaglevEMSEnv()
    with pytest.raises(err) as info:
        env.reset(seed=0, options={key: value})
    assert isinstance(info.value, MaglevGymError) and isinstance(info.value, ValueError)
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    with pytest.raises(err):
        MaglevEMSEnv(**{key: value})
    venv = MaglevEMSVectorEnv(2)
    with pytest.raises(err):
        venv.reset(seed=0, options={key: value})
    env.reset(seed=0)  # the env is still usable


def test_bounds_follow_their_definitions():
    assert I_LO == pytest.approx(-20.0) and I_HI == pytest.approx(40.0)
    s = SensorSpec()
    for name in ("gap", "flux", "current", "accel"):
        lo, hi = getattr(s, f"{name}_range")
        SensorSpec(**{f"{name}_noise": NOISE_RANGE_FRACTION * (hi - lo)})  # at the bound
        with pytest.raises(SensorError, match=f"{name}_noise"):
            SensorSpec(**{f"{name}_noise": NOISE_RANGE_FRACTION * (hi - lo) * 1.01})
    # a wider sensor range allows more noise: the bound is the range's, not a constant
    SensorSpec(gap_noise=0.01, gap_range=(-0.05, 0.10))
    # the current bound follows the plant and the amplifier: hotter coil, lower bound
    env = MaglevEMSEnv(params={"R_factor": 1.3})
    hi = (P.u_o + U_SPAN) / (P.R * 1.3)
    env.reset(seed=0, options={"initial_state": {"current": hi * 0.999}})
    with pytest.raises(InitialStateError, match=f"{hi:.6g}"):
        env.reset(seed=0, options={"initial_state": {"current": hi * 1.001}})


@pytest.mark.parametrize("state", [{"current": I_HI, "velocity": VELOCITY_MAX},
                                   {"current": I_LO, "velocity": -VELOCITY_MAX},
                                   {"current": 0.0}])
def test_inputs_at_the_bounds_give_finite_states(state):
    env = MaglevEMSEnv(track={"mode": "both", "roughness": ROUGHNESS_MAX, "speed": SPEED_MAX,
                              "gradient": GRADIENT_MAX},
                       sensors={k: NOISE_RANGE_FRACTION * (hi - lo) for k, (lo, hi) in (
                           ("gap_noise", (-0.01, 0.06)), ("flux_noise", (-3.0, 3.0)),
                           ("current_noise", (-100.0, 100.0)))})
    obs, info = env.reset(seed=1, options={"initial_state": state})
    assert info["current"] == pytest.approx(state["current"])
    for _ in range(20):
        obs, _, term, _, info = env.step(np.zeros(1, np.float32))
        assert np.all(np.isfinite(obs)) and all(
            math.isfinite(info[k]) for k in ("true_gap", "current", "velocity"))
        if term:
            break
