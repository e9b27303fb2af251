"""Tests of the core package's tidied structure (issue 7, section 3)."""

from __future__ import annotations

import importlib

import numpy as np
import pytest

import maglev_gym.scenarios as scenarios
from maglev_gym.faults import DEFAULT_MAGNITUDES, FAULT_TYPES, make_fault


# ------------------------------------------------------- 1. scenarios package
@pytest.mark.parametrize("module", ["scenario", "catalogue", "sampler"])
def test_scenarios_is_a_package_of_one_module_per_job(module):
    mod = importlib.import_module(f"maglev_gym.scenarios.{module}")
    for name in mod.__all__:
        assert getattr(scenarios, name) is getattr(mod, name)
    assert set(mod.__all__) <= set(scenarios.__all__)


def test_severity_table_drives_both_directions():
    rules = scenarios.SEVERITY_RULES
    assert set(rules) == set(FAULT_TYPES) - {"stuck", "dropout"}
    rng = np.random.default_rng(0)
    for ftype, rule in rules.items():
        for sensor in scenarios.FAULT_SENSORS:
            unit = rule.unit_for(sensor, ftype)
            for _ in range(20):
                scale = float(rng.uniform(0.5, 2.0))
                sign = 1.0 if rng.random() < 0.5 else -1.0
                spec = {"type": ftype, "sensor": sensor,
                        rule.key: rule.base + (sign if rule.signed else 1.0) * scale * unit}
                make_fault(spec)  # a valid fault
                assert scenarios.fault_severity(spec) == pytest.approx(scale, rel=1e-12)
            # the nominal fault (key omitted: the type's default) has severity 1
            assert scenarios.fault_severity({"type": ftype, "sensor": sensor}) == pytest.approx(1.0)
    assert rules["gain"].unit_for("gap", "gain") == pytest.approx(1.0 - DEFAULT_MAGNITUDES["gain"]
                                                                  ["gap"])
    assert scenarios.fault_severity({"type": "stuck", "sensor": "gap"}) is None
    assert scenarios.fault_severity({"type": "spike", "sensor": "gap"}) is None


def test_sampled_fault_parameters_follow_the_severity_table():
    for sc in scenarios.ScenarioSampler("test", fault_prob=1.0).samples(40):
        (f,) = sc.faults
        rule = scenarios.SEVERITY_RULES.get(f["type"])
        sev = scenarios.fault_severity(f)
        if rule is None:
            assert sev is None
        else:
            assert 1.0 - 1e-9 <= sev < 1.5 + 1e-9
