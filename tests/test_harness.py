"""The benchmark harness (maglev_gym.evaluation): plug-in registry, CIs, classification, CLIs."""

from __future__ import annotations

import ast
import importlib
import json
import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from maglev_gym.evaluation import (
    UNKNOWN_TYPE,
    Diagnosis,
    Policy,
    PolicyError,
    as_diagnosis,
    make_policy,
    policy_label,
    registry,
    rollout,
)
from maglev_gym.evaluation.classification import ClassificationCounts
from maglev_gym.evaluation.leaderboard import format_terminal as leaderboard_terminal
from maglev_gym.evaluation.leaderboard import main as leaderboard_main
from maglev_gym.evaluation.metrics import confidence_intervals
from maglev_gym.faults import FAULT_TYPE_IDS, fault_type_name

ev = importlib.import_module("maglev_gym.evaluation.evaluate")  # the module, not the function

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------- entry points
def test_policy_registered_from_outside_through_entry_point(tmp_path, monkeypatch):
    """A package outside the repo, installed with an entry point, is found by name."""
    (tmp_path / "extpol.py").write_text(textwrap.dedent("""
        import numpy as np
        from maglev_gym.evaluation.registry import register_policy, register_scheme

        class Hold:
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                obs = np.atleast_2d(obs)
                return np.zeros((obs.shape[0], 1)), state

        def register():
            register_policy("ext-hold", lambda params=None, dt=1e-3: Hold())
            register_scheme("ext", lambda rest, params=None, dt=1e-3: Hold(),
                            label=lambda rest: "ext:" + rest.upper())
    """))
    dist = tmp_path / "extpol-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: extpol\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text(
        f"[{registry.ENTRY_POINT_GROUP}]\nextpol = extpol:register\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry.load_plugins()  # the installed plug-ins first, so the undo keeps them
    for table in ("_NAMES", "_SCHEMES", "_LOADERS"):
        monkeypatch.setattr(registry, table, dict(getattr(registry, table)))
    registry.load_plugins(reload=True)
    assert "ext-hold" in registry.registered_policies()
    pol = make_policy("ext-hold")
    assert isinstance(pol, Policy) and not hasattr(pol, "reset")  # reset() is optional
    assert rollout(pol, "nominal-rough", 0).terminated  # u = 0: the magnet drops
    assert policy_label("ext:abc") == "ext:ABC" and "ext" in registry.registered_schemes()
    # the baselines plug-in registered through the same group
    assert {"paper", "paper-ftc"} <= set(registry.registered_policies())
    assert "ftc" in registry.registered_schemes()


def test_registry_errors(tmp_path):
    with pytest.raises(PolicyError, match="ftc:<controller"):
        make_policy("nope")  # the message lists names and schemes
    z = tmp_path / "model.zip"
    z.write_bytes(b"PK\x03\x04\xaa\xbb binary")
    with pytest.raises(PolicyError, match="sb3:"):
        make_policy(str(z))
    with pytest.raises(PolicyError, match="':'"):
        registry.register_policy("a:b", lambda p=None, dt=1e-3: None)
    with pytest.raises(PolicyError, match="already registered"):
        registry.register_policy("paper", lambda p=None, dt=1e-3: None)


def test_as_diagnosis():
    d = as_diagnosis((np.array([True, False]), np.array([0, -1])), 2)
    assert isinstance(d, Diagnosis) and d.fault_type.tolist() == [UNKNOWN_TYPE, 0]
    with pytest.raises(TypeError, match="entries"):
        as_diagnosis((np.array([True]), np.array([0, 1])), 2)


# ---------------------------------------------------------------- CIs
def test_confidence_intervals_against_scipy():
    rng = np.random.default_rng(1)
    x = rng.normal(2.0, 0.5, 12)
    rows = [{"a": float(v), "ok": bool(v > 2), "none": None, "n": math.nan} for v in x]
    ci = confidence_intervals(rows)
    lo, hi = scipy.stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=scipy.stats.sem(x))
    assert ci["a"]["low"] == pytest.approx(lo) and ci["a"]["high"] == pytest.approx(hi)
    assert ci["a"]["n"] == 12 and ci["none"] is None and math.isnan(ci["n"]["mean"])
    k = int(sum(r["ok"] for r in rows))
    p, z, n = k / 12, scipy.stats.norm.ppf(0.975), 12  # Wilson score interval, by hand
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert ci["ok"]["low"] == pytest.approx(c - h) and ci["ok"]["high"] == pytest.approx(c + h)


# ------------------------------------------------------- classification
def test_classification_counts_by_hand():
    """Ten steps, gap fault from step 4 (bias), alarm from 6, isolating flux at 6, gap from 7."""
    T, ns = 10, 3
    fa = np.zeros((T, ns), bool)
    fa[4:, 0] = True
    lab = np.zeros((T, ns), np.int64)
    bias = FAULT_TYPE_IDS["bias"] if isinstance(FAULT_TYPE_IDS, dict) else 1
    lab[4:, 0] = bias
    alarm = np.zeros(T, bool)
    alarm[2] = True  # a false alarm step
    alarm[6:] = True
    iso = np.full(T, -1)
    iso[6] = 1
    iso[7:] = 0
    ftype = np.where(alarm, UNKNOWN_TYPE, 0)
    c = ClassificationCounts(("gap", "flux", "current"))
    c.add_steps(fa, lab, alarm, iso, ftype)
    s = c.summary()
    o = s["overall"]
    assert (o["faulty_steps"], o["detected_steps"], o["isolated_ok"]) == (6, 4, 3)
    assert (o["healthy_steps"], o["false_alarm_steps"]) == (4, 1)
    assert o["detection_rate"] == 4 / 6 and o["false_alarm_rate"] == 1 / 4
    assert o["correct_diagnosis_rate"] == 3 / 4
    g = [r for r in s["per_group"] if r["sensor"] == "gap"]
    assert len(g) == 1 and g[0]["fault_type"] == fault_type_name(bias)
    assert s["sensor_confusion"]["gap"] == {"none": 2, "flux": 1, "gap": 3}
    assert s["sensor_confusion"]["none"] == {"none": 4}  # the false alarm isolated nothing
    assert s["type_confusion"][fault_type_name(bias)]["unknown"] == 4
    assert s["type_confusion"]["healthy"]["unknown"] == 1
    empty = ClassificationCounts(("gap",)).summary()
    assert math.isnan(empty["overall"]["detection_rate"])  # undefined, not 0
    assert empty["detection_delay"]["missed"] == 0
    assert math.isnan(empty["detection_delay"]["median"])


def test_observers_see_every_sample():
    seen = []
    rec = rollout(make_policy("paper-ftc"), "paper-gap-failure-gradient", 0,
                  observers=[lambda s: seen.append((s.k, s.diagnosis.alarm[0],
                                                    s.signals["residual_circuit"][0]))])
    assert [k for k, _, _ in seen] == list(range(rec.t.size))
    np.testing.assert_array_equal([a for _, a, _ in seen], rec.alarm)
    np.testing.assert_array_equal([r for _, _, r in seen], rec.signals["residual_circuit"])


# ----------------------------------------------------------------- CLIs
def test_evaluate_split_json_has_ci_and_classification(tmp_path, capsys):
    out = tmp_path / "r.json"
    ev.main(["--policy", "paper", "--policy", "paper-ftc", "--split", "test", "--episodes", "3",
             "--json", str(out)])
    data = json.loads(out.read_text())
    assert [d["policy"] for d in data] == ["paper", "paper-ftc"]
    assert all(d["scenario"] == "split:test" and len(d["per_seed"]) == 3 for d in data)
    paper, ftc = data
    assert paper["classification"] is None and paper["metrics"]["false_alarms"] is None
    assert ftc["classification"]["overall"]["healthy_steps"] > 0
    assert set(ftc["ci95"]["survived"]) == {"mean", "low", "high", "n"}
    assert ftc["ci95"]["survived"]["low"] <= ftc["metrics"]["survived"]
    table = capsys.readouterr().out
    assert "gap_peak [mm]" in table and "inf" not in table
    assert max(map(len, table.splitlines())) <= ev.TABLE_WIDTH
    assert "'-': does not exist" in table and "n: episodes" in table
    wide = ev.format_table(data, None)
    assert "detection_delay [ms]" in wide and "settling_time [s]" in wide and "--wide" not in wide
    assert max(map(len, wide.splitlines())) > ev.TABLE_WIDTH


def test_evaluate_scenario_file_and_unknown_name(tmp_path, capsys):
    from maglev_gym.scenarios import get_scenario

    d = get_scenario("bias-gap").to_dict()
    d["name"] = "my-case"
    f = tmp_path / "case.json"
    f.write_text(json.dumps(d))
    (res,) = ev.main(["--policy", "paper", "--scenario", str(f), "--seeds", "1"])
    assert res["scenario"] == "my-case"
    with pytest.raises(SystemExit):
        ev.main(["--policy", "paper", "--scenario", "no-such"])
    err = capsys.readouterr().err
    assert "nominal-rough" in err and "paper-gap-failure-rough" in err  # the catalogue listed


def test_baselines_evaluate_alias(capsys):
    from baselines.evaluate import main

    (res,) = main(["--controller", "paper", "--scenario", "nominal-rough", "--seeds", "1"])
    assert res["policy"] == "paper"


def test_leaderboard_writes_both_files(tmp_path):
    board = leaderboard_main(["--policy", "paper", "--policy", "paper-ftc", "--out",
                              str(tmp_path), "--seeds", "1", "--episodes", "2"])
    md = (tmp_path / "leaderboard.md").read_text()
    data = json.loads((tmp_path / "leaderboard.json").read_text())
    assert "`paper-ftc`" in md and "Test split" in md and "[" in md
    terminal = leaderboard_terminal(data)
    assert "paper-ftc" in terminal and max(map(len, terminal.splitlines())) <= 100
    assert data["policies"] == ["paper", "paper-ftc"] == board["policies"]
    cat = {r["policy"]: r for r in data["catalogue"]}
    assert cat["paper"]["episodes"] == len(data["catalogue_scenarios"])
    assert cat["paper"]["classification"] is None
    survived = {k: v["figures"]["survived"]["mean"] for k, v in cat.items()}
    assert survived["paper-ftc"] > survived["paper"]
    # each policy's "trained by" from its design, and the denominators below the count
    from baselines.gains import FDI_TRAINED_BY, PAPER_TRAINED_BY

    assert cat["paper"]["trained_by"] == PAPER_TRAINED_BY
    assert cat["paper-ftc"]["trained_by"] == f"{PAPER_TRAINED_BY}; {FDI_TRAINED_BY}"
    assert "| trained by |" in md and f"| `paper` | {PAPER_TRAINED_BY} |" in md
    iso = cat["paper-ftc"]["figures"]["isolation_correct"]
    assert iso["n"] <= cat["paper-ftc"]["episodes"]
    line = next(x for x in md.splitlines() if x.startswith("| `paper-ftc` |"))
    assert (f"({iso['n']})" in line) == (iso["n"] < cat["paper-ftc"]["episodes"])
    # the normalisation's upper reference is run too, in a row of its own, never ranked
    assert data["added"] == ["oracle-ftc"] and data["references"] == ["oracle-ftc"]
    assert cat["oracle-ftc"]["reference"] and not cat["paper-ftc"]["reference"]
    assert survived["oracle-ftc"] == 1.0
    assert [r["episodes"] for r in data["ood"]] == [2, 2, 2]
    assert md.index("*references*") < md.index("`oracle-ftc`") and "Ood split" in md
    scores = data["scores"]["catalogue"]["survived"]
    assert scores["policies"]["paper"]["iqm"] == 0.0
    assert scores["policies"]["oracle-ftc"]["iqm"] == 1.0
    assert "drift-flux" in scores["tasks"]  # paper-ftc loses it, the oracle does not
    assert "nominal-rough" in scores["left_out"]  # every policy survives it
    assert scores["policies"]["paper"]["p_improvement"]["estimate"] < 0.5
    for name in ("catalogue-survived", "ood-episode_return"):
        assert (tmp_path / f"profile-{name}.png").is_file()


# ------------------------------------------------------------ structure
def _imports(path: Path, pkg: str) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def _modules() -> dict[str, Path]:
    mods = {}
    for top in ("maglev_gym", "baselines", "training"):
        for p in (ROOT / top).rglob("*.py"):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = p
    return mods


def test_maglev_gym_imports_no_method_package():
    for name, path in _modules().items():
        if name.startswith("maglev_gym"):
            bad = {m for m in _imports(path, name) if m.split(".")[0] in ("baselines", "training")}
            assert not bad, f"{name} imports {bad}"


def test_no_import_cycles():
    """No two project modules import each other, directly or through others (any scope)."""
    mods = _modules()
    graph = {n: {m for m in _imports(p, n) if m in mods and m != n} for n, p in mods.items()}
    # a package's __init__ is not an edge target for its own submodules' imports of names
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                cyc = stack[stack.index(m):] + [m]
                if not all(a.startswith(b + ".") or b.startswith(a + ".")
                           for a, b in zip(cyc, cyc[1:], strict=False)):
                    raise AssertionError(f"import cycle: {' -> '.join(cyc)}")
            elif m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    sys.setrecursionlimit(10000)
    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_no_module_imports_another_modules_private_names():
    """What one module takes from another is public there (no ``from x import _y``)."""
    found = []
    for top in ("maglev_gym", "baselines", "training", "benchmarks"):
        for path in (ROOT / top).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module \
                        and node.module.split(".")[0] in ("maglev_gym", "baselines", "training"):
                    found += [f"{path.relative_to(ROOT)}: from {node.module} import {a.name}"
                              for a in node.names
                              if a.name.startswith("_") and not a.name.startswith("__")]
    assert found == []


# ------------------------------------------------- per-env scenarios, streaming
def _close(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b or abs(a - b) <= 1e-12 * max(1, abs(a))
    return a == b


@pytest.fixture(scope="module")
def split_runs():
    from maglev_gym.evaluation.rollout import rollout_stream, rollout_vector
    from maglev_gym.scenarios import fixed_split

    pol = make_policy("paper-ftc")
    scs = fixed_split("test", 6) + [get_scen("nominal-gradient")]
    seeds = list(range(len(scs)))
    return pol, scs, seeds, rollout_vector(pol, scs, seeds), rollout_stream(pol, scs, seeds)


def get_scen(name):
    from maglev_gym.scenarios import get_scenario

    return get_scenario(name)


def test_vector_run_with_one_scenario_per_env_equals_single(split_runs):
    pol, scs, seeds, recs, _ = split_runs
    assert [r.scenario for r in recs] == [s.name for s in scs]
    for sc, s, rv in zip(scs, seeds, recs, strict=True):
        r1 = rollout(pol, sc, s)
        for k in ("t", "gap", "voltage", "alarm", "isolated", "fault_label"):
            np.testing.assert_array_equal(getattr(rv, k), getattr(r1, k), err_msg=(sc.name, k))


def test_stream_gives_the_same_figures_as_the_records(split_runs):
    from maglev_gym.evaluation.classification import classify_records

    _, _, _, recs, (sums, counts) = split_runs
    assert any(not math.isnan(r.metrics()["settling_time"]) for r in recs)  # a gradient run
    for r, e in zip(recs, sums, strict=True):
        full = r.metrics()
        assert set(full) == set(e.metrics)
        for k, v in full.items():
            assert _close(v, e.metrics[k]), (r.scenario, k, v, e.metrics[k])
        assert (e.terminated, e.truncated) == (r.terminated, r.truncated)
    ref = classify_records(recs)
    got = counts.summary()
    assert got["overall"] == ref["overall"] and got["per_group"] == ref["per_group"]
    assert got["sensor_confusion"] == ref["sensor_confusion"]
    assert got["type_confusion"] == ref["type_confusion"]
    np.testing.assert_array_equal(got["detection_delay"]["values"],
                                  ref["detection_delay"]["values"])


def test_stream_memory_does_not_grow_with_episode_length():
    import tracemalloc

    from maglev_gym.evaluation.rollout import rollout_stream
    from maglev_gym.scenarios import Scenario

    pol = make_policy("paper-ftc")
    base = get_scen("paper-gap-failure-rough").to_dict()
    rollout_stream(pol, Scenario.from_dict(dict(base, name="warm", duration=0.2)), [0, 1])
    peaks = {}
    for dur in (1.5, 4.5):
        sc = Scenario.from_dict(dict(base, name=f"d{dur}", duration=dur))
        tracemalloc.start()
        sums, _ = rollout_stream(pol, sc, list(range(128)))
        peaks[dur] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert sums[0].metrics["duration"] == pytest.approx(dur)
    # three times the steps, (nearly) the same memory; a full record would need ~3x
    assert peaks[4.5] < 1.3 * peaks[1.5] + 2e5, peaks


def test_evaluate_stream_and_vector_split_equal_serial():
    pol = make_policy("paper-ftc")
    serial, _ = ev.evaluate_split(pol, "val", 4)
    vec, _ = ev.evaluate_split(pol, "val", 4, vector=True)
    stream, recs = ev.evaluate_split(pol, "val", 4, stream=True)
    assert recs == []
    assert serial["per_seed"] == vec["per_seed"]
    for a, b in zip(serial["per_seed"], stream["per_seed"], strict=True):
        assert all(_close(a[k], b[k]) for k in a), (a, b)
    assert serial["classification"]["overall"] == stream["classification"]["overall"]


def test_modules_stay_small():
    """A module does one job: none of the project's modules is over 800 lines."""
    big = {n: len(p.read_text().splitlines()) for n, p in _modules().items()}
    assert not {n: k for n, k in big.items() if k > 800}, big


def test_no_reaching_into_privates():
    """No module reads another object's ``_private`` attribute (``self``/``cls``/``super()``
    aside): classes talk through their public protocols."""
    bad = []
    for name, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                v = node.value
                if isinstance(v, ast.Name) and v.id in ("self", "cls"):
                    continue
                if isinstance(v, ast.Call) and getattr(v.func, "id", "") == "super":
                    continue
                bad.append(f"{name}:{node.lineno} {ast.unparse(node)}")
    assert not bad, bad
