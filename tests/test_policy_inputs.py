"""Every registered policy's ``predict`` refuses an observation that is not real numbers
with one typed error (:func:`maglev_gym.evaluation.interfaces.as_observation`)."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_gym.errors import MaglevGymError
from maglev_gym.evaluation.interfaces import (
    GroundTruth,
    ObservationError,
    as_observation,
    is_privileged,
)
from maglev_gym.evaluation.registry import make_policy, registered_policies

BAD = [
    ("strings", np.array(["0.015", "1.0", "10.0"])),
    ("a list of strings", ["a", "b", "c"]),
    ("object array", np.array([0.015, None, 10.0], dtype=object)),
    ("numeric object array", np.array([0.015, 1.0, 10.0], dtype=object)),
    ("complex", np.array([0.015, 1.0, 10.0]) + 0j),
    ("ragged", [[0.015, 1.0], [10.0]]),
]


@pytest.mark.parametrize(("what", "obs"), BAD, ids=[b[0] for b in BAD])
def test_as_observation_refuses_non_numeric(what, obs):
    with pytest.raises(ObservationError, match="real numbers"):
        as_observation(obs)


def test_as_observation_keeps_numbers():
    a = np.array([0.015, 1.0, 10.0])
    assert as_observation(a) is a
    np.testing.assert_array_equal(as_observation([1, 2, 3]), [1.0, 2.0, 3.0])
    assert as_observation(np.array([1, 2], dtype=np.int32)).dtype == np.float64
    assert issubclass(ObservationError, MaglevGymError) and issubclass(ObservationError,
                                                                      ValueError)


@pytest.mark.parametrize("name", registered_policies())
def test_every_policy_refuses_non_numeric_observations(name):
    pol = make_policy(name)
    good = np.array([[0.015, 1.0, 10.0]])
    # a reference policy is told the ground truth before each sample, as the rollouts do
    truth = GroundTruth(0, np.zeros(1), np.zeros((1, 3), bool), np.zeros((1, 3), np.int64),
                        np.full((1, 3), np.inf))

    def tell():
        if is_privileged(pol):
            pol.observe_truth(truth)

    tell()
    a, _ = pol.predict(good, episode_start=np.ones(1, bool))
    assert np.all(np.isfinite(a))
    for what, obs in BAD:
        tell()
        with pytest.raises(ObservationError, match="real numbers"):
            pol.predict(obs, episode_start=np.ones(1, bool))
        tell()
        assert pol.predict(good, episode_start=np.ones(1, bool))[0].shape == a.shape, what
