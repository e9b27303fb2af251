"""Episode specs built with the shared per-configuration samplers are those of fresh ones."""

from __future__ import annotations

from training.fdi import episodes
from training.fdi.episodes import EpisodeConfig, episode_spec


def _rows(split, idx, cfg):
    return [(episode_spec(split, i, cfg).row(), episode_spec(split, i, cfg).scenario.to_dict())
            for i in idx]


def test_cached_samplers_give_the_specs_of_fresh_ones():
    a = EpisodeConfig()
    b = EpisodeConfig(seed=2, double_share=1.0, fault_types=["bias"])  # a list: hashed as tuple
    episodes._sampler.cache_clear()
    first = _rows("val", range(40), a)
    other = _rows("val", range(40), b)
    again = _rows("val", range(40), a)  # after the other configuration's samplers
    episodes._sampler.cache_clear()
    fresh = _rows("val", range(40), a)
    assert first == again == fresh
    assert first != other
    faulty = [r for r, _ in other if r["n_faults"]]
    assert faulty and all(r["fault_type"] == "bias" for r in faulty)
    doubles = [r for r in faulty if r["n_faults"] == 2]
    assert doubles and all(r["second_type"] == "bias" and r["second_sensor"] != r["fault_sensor"]
                           for r in doubles)
