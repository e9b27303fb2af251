"""The examples of docs/faults.md build through the public API and do what the page says.

Every fenced ``json`` block of the page is one of: a fault spec (a dict with ``"type"``), a
composition (a list of fault specs), a :class:`~maglev_gym.scenarios.Scenario` (a dict with
``"name"``) or reset options (a dict of :data:`maglev_gym.config.OPTION_KEYS`). Each is
built with the functions the env uses (``make_faults``, ``FaultSet``, ``Scenario``) and run
in a short open-loop episode held at equilibrium (no track input, so the unstable plant stays
suspended), checking ``info["fault_active"]``, ``fault_type``, ``fault_label`` and
``fault_onset`` at every step against the windows written in the example. The ``python``
blocks are executed in order, in one namespace.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import maglev_gym  # noqa: F401  (registers MaglevEMS-v0)
from maglev_gym import faults as faults_module
from maglev_gym.config import OPTION_KEYS
from maglev_gym.faults import FAULT_REGISTRY, FAULT_TYPE_IDS, FAULT_TYPES, FaultSet, make_faults
from maglev_gym.scenarios import Scenario
from maglev_gym.sensors import SENSOR_NAMES

DOC = Path(__file__).resolve().parents[1] / "docs" / "faults.md"
FENCE = re.compile(r"^```([\w-]*)[ \t]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)
NOISELESS = {"accelerometer": True, "gap_noise": 0.0, "flux_noise": 0.0, "current_noise": 0.0,
             "accel_noise": 0.0}
BUILTIN_TYPES = sorted(
    {name for name, cls in FAULT_REGISTRY.items() if cls.__module__ == faults_module.__name__}
    | set(FAULT_TYPES)
)


def _blocks(lang: str) -> list[str]:
    return [m.group(2) for m in FENCE.finditer(DOC.read_text(encoding="utf-8"))
            if m.group(1) == lang]


def _kind(example) -> str:
    if isinstance(example, list):
        return "composition"
    if isinstance(example, dict) and "type" in example:
        return "fault"
    if isinstance(example, dict) and "name" in example:
        return "scenario"
    if isinstance(example, dict) and example and set(example) <= set(OPTION_KEYS):
        return "options"
    return "unknown"


def _examples() -> list[tuple[str, str, object]]:
    """``(id, kind, parsed)`` of every json block (a JSON error fails collection loudly)."""
    out = []
    for k, text in enumerate(_blocks("json")):
        try:
            parsed = json.loads(text)
        except json.JSONDecodeError as err:
            raise AssertionError(
                f"docs/faults.md json block #{k} is not JSON: {err}\n{text}") from err
        kind = _kind(parsed)
        label = parsed["type"] if kind == "fault" else kind
        out.append((f"json{k}-{label}-{parsed.get('sensor', '')}".rstrip("-")
                    if kind == "fault" else f"json{k}-{label}", kind, parsed))
    return out


EXAMPLES = _examples()
FAULTS = [(i, ex) for i, kind, ex in EXAMPLES if kind == "fault"]


def _episode_setup(kind: str, example) -> tuple[dict, list[dict]]:
    """Reset options for the example's episode and the fault specs it must produce."""
    if kind == "fault":
        return {"faults": [example]}, [example]
    if kind == "composition":
        return {"faults": example}, list(example)
    if kind == "scenario":
        # Open loop: drop the track input so that the held equilibrium survives.
        return {"scenario": example, "track": "none"}, list(example["faults"])
    if kind == "options":
        return {**example, "track": "none"}, list(example.get("faults", []))
    raise AssertionError(f"unclassifiable json example {example!r}")


def _window(spec: dict) -> tuple[float, float]:
    onset = float(spec.get("onset", 0.0))
    duration = spec.get("duration")
    return onset, (math.inf if duration is None else onset + float(duration))


def _run(options: dict, specs: list[dict]):
    """Run the episode until every window has opened (and closed, if finite); return history."""
    env = gym.make("MaglevEMS-v0", track="none", sensors=NOISELESS)
    base = env.unwrapped
    obs, info = env.reset(seed=0, options=options)
    # The action that holds the initial (equilibrium) current: reset's voltage is R_eff I.
    action = np.array([(info["voltage"] - base.params.u_o) / base.u_span])
    times = [t for s in specs for t in _window(s) if math.isfinite(t)]
    n_steps = int(round((max(times) + 0.01) / base.dt))
    history = [(obs.copy(), info)]
    for _ in range(n_steps):
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated, info.get("termination_reason")
        assert not truncated
        history.append((obs.copy(), info))
    names = base.sensor_names
    space = base.observation_space
    env.close()
    return names, space, history


# ----------------------------------------------------------------------------- the page
def test_page_has_examples_of_every_kind():
    kinds = [kind for _, kind, _ in EXAMPLES]
    unknown = [ex for _, kind, ex in EXAMPLES if kind == "unknown"]
    assert not unknown, f"json blocks that are neither faults, lists, scenarios nor options: " \
                        f"{unknown}"
    for kind in ("fault", "composition", "scenario", "options"):
        assert kind in kinds, f"docs/faults.md has no {kind} example"
    assert _blocks("python"), "docs/faults.md has no python example"


def test_every_builtin_fault_type_has_a_complete_example():
    """One example per built-in type giving every key that type accepts."""
    assert set(FAULT_TYPES) <= set(FAULT_REGISTRY)
    complete = {ex["type"] for _, ex in FAULTS
                if ex["type"] in FAULT_REGISTRY
                and set(ex) == set(FAULT_REGISTRY[ex["type"]].allowed_keys())}
    missing = [t for t in BUILTIN_TYPES if t not in complete]
    assert not missing, f"docs/faults.md lacks a complete example of fault type(s) {missing}"


@pytest.mark.parametrize("example", [ex for _, ex in FAULTS], ids=[i for i, _ in FAULTS])
def test_fault_example_builds_as_written(example):
    (fault,) = make_faults([example])
    assert fault.type_name == example["type"]
    resolved = fault.to_dict()
    # The values the page writes are the values the fault holds (no silent normalisation).
    assert {k: resolved[k] for k in example} == example
    assert make_faults([resolved])[0].to_dict() == resolved
    FaultSet([fault], SENSOR_NAMES)


@pytest.mark.parametrize(
    ("kind", "example"),
    [(kind, ex) for _, kind, ex in EXAMPLES if kind != "fault"],
    ids=[i for i, kind, _ in EXAMPLES if kind != "fault"],
)
def test_composite_example_builds(kind, example):
    if kind == "composition":
        assert len(example) >= 2
        FaultSet.from_specs(example, SENSOR_NAMES)
        specs = example
    elif kind == "scenario":
        sc = Scenario.from_dict(example)
        assert Scenario.from_json(json.dumps(example)) == sc
        assert Scenario.from_json(sc.to_json()) == sc
        specs = example["faults"]
        assert sc.to_options()["faults"] == [f.to_dict() for f in make_faults(specs)]
    else:
        specs = example.get("faults", [])
    for spec in specs:  # values as written are the values held
        resolved = make_faults([spec])[0].to_dict()
        assert {k: resolved[k] for k in spec} == spec
    # The whole example is accepted by the env as written (track included).
    env = gym.make("MaglevEMS-v0")
    options = {"scenario": example} if kind == "scenario" else (
        {"faults": example} if kind == "composition" else example)
    _, info = env.reset(seed=0, options=options)
    if kind == "scenario":
        assert info["scenario"] == example["name"]
    for spec in specs:
        s = env.unwrapped.sensor_names.index(spec["sensor"])
        assert math.isfinite(info["fault_onset"][s])
    env.close()


# --------------------------------------------------------------------------- episodes
@pytest.mark.parametrize(("kind", "example"), [(kind, ex) for _, kind, ex in EXAMPLES],
                         ids=[i for i, _, _ in EXAMPLES])
def test_example_fault_becomes_active_at_its_onset(kind, example):
    options, specs = _episode_setup(kind, example)
    assert specs, "an example without faults"
    names, _, history = _run(options, specs)
    for spec in specs:
        assert spec["sensor"] in names
    for _, info in history:
        t = info["time"]
        for s, name in enumerate(names):
            mine = [f for f in specs if f["sensor"] == name]
            open_ = [f for f in mine if _window(f)[0] <= t < _window(f)[1]]
            expected = open_[0]["type"] if open_ else "none"
            assert bool(info["fault_active"][s]) == bool(open_), (t, name)
            assert info["fault_type"][s] == expected, (t, name)
            assert int(info["fault_label"][s]) == FAULT_TYPE_IDS[expected], (t, name)
            first = min((_window(f)[0] for f in mine), default=math.inf)
            assert info["fault_onset"][s] == first
    # Explicitly: each fault is active at the first reading at or after its onset.
    for spec in specs:
        onset = _window(spec)[0]
        s = names.index(spec["sensor"])
        at = next(info for _, info in history if info["time"] >= onset)
        assert at["fault_active"][s], (spec, at["time"])


@pytest.mark.parametrize("example", [ex for _, ex in FAULTS], ids=[i for i, _ in FAULTS])
def test_fault_example_reading_follows_the_table(example):
    """Noiseless sensors: the faulty reading is the page's formula of the healthy one."""
    names, space, history = _run({"faults": [example]}, [example])
    (fault,) = make_faults([example])
    s = names.index(example["sensor"])
    lo, hi = space.low[s], space.high[s]
    truth = {"gap": "true_gap", "flux": "flux", "current": "current", "accel": "zddot"}
    onset, end = _window(example)
    m = fault.magnitude
    pre = None
    seen_inside = 0
    for obs, info in history:
        t = info["time"]
        y = info[truth[example["sensor"]]]
        reading = obs[s]
        if not onset <= t < end:
            assert reading == pytest.approx(np.clip(y, lo, hi), rel=1e-12, abs=1e-15)
            if t < onset:
                pre = reading
            continue
        seen_inside += 1
        kind = example["type"]
        if kind == "bias":
            expected = y + m
        elif kind == "drift":
            expected = y + m * (t - onset)
        elif kind == "gain":
            expected = y * m
        elif kind == "stuck":
            expected = pre if pre is not None else reading
        elif kind == "dropout":
            if fault.value == "nan":
                assert math.isnan(reading)
                continue
            expected = fault.value
        elif kind == "intermittent":
            assert reading == 0.0 or reading == pytest.approx(y, rel=1e-12, abs=1e-15)
            continue
        elif kind == "coloured_zero":
            assert math.isfinite(reading)
            assert abs(reading - np.clip(fault.level, lo, hi)) < 8 * m + 1e-12
            continue
        else:  # noise and any other random type: finite, inside the range
            assert math.isfinite(reading) and lo <= reading <= hi
            continue
        assert reading == pytest.approx(np.clip(expected, lo, hi), rel=1e-9, abs=1e-12), t
    assert seen_inside > 0


# ---------------------------------------------------------------------- python blocks
def test_python_examples_run(tmp_path, monkeypatch):
    scenarios = [text for text in _blocks("json") if _kind(json.loads(text)) == "scenario"]
    (tmp_path / "my-scenario.json").write_text(scenarios[0], encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "docs_faults_examples"}
    for k, code in enumerate(_blocks("python")):
        exec(compile(code, f"docs/faults.md python block #{k}", "exec"), namespace)


# ------------------------------------------------------------------ README's examples
README = DOC.parents[1] / "README.md"


def _readme_section(title: str) -> str:
    text = README.read_text(encoding="utf-8")
    body = text.split(f"\n## {title}\n", 1)[1]
    return body.split("\n## ", 1)[0]


def _fenced(text: str, lang: str) -> list[str]:
    return [m.group(2) for m in FENCE.finditer(text) if m.group(1) == lang]


def test_readme_is_a_front_page():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200
    for link in re.findall(r"\]\((docs/[^)#]+)\)", "\n".join(lines)):
        assert (README.parent / link).exists(), link


def test_readme_test_command_is_what_ci_runs():
    (command,) = _fenced(_readme_section("Test"), "bash")
    ci = (README.parent / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert command.strip() in ci
    (install,) = _fenced(_readme_section("Install"), "bash")
    assert command.strip().startswith(install.strip() + " && ")


def test_readme_quick_start_runs_as_printed(capsys):
    (code,) = _fenced(_readme_section("Quick start"), "python")
    exec(compile(code, "README.md quick start", "exec"), {"__name__": "readme_quick_start"})
    out = capsys.readouterr().out
    # paper-ftc flies through the gap-sensor failure and isolates the gap sensor
    assert "t = 5.000 s" in out and "alarm = True" in out and "isolated sensor = 0" in out


def test_readme_own_policy_runs_as_printed(tmp_path, monkeypatch):
    import subprocess
    import sys

    section = _readme_section("Score your own policy")
    (policy_file,) = [b for b in _fenced(section, "python") if b.startswith("# my_policy.py")]
    assert len([ln for ln in policy_file.splitlines() if ln.strip()]) <= 20
    (tmp_path / "my_policy.py").write_text(policy_file, encoding="utf-8")
    (command,) = [b for b in _fenced(section, "bash") if "my_policy.py:make" in b]
    env = {**__import__("os").environ, "PYTHONPATH": str(README.parent)}
    out = subprocess.run(command.strip().replace("python ", f"{sys.executable} ", 1),
                         shell=True, cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [ln for ln in out.stdout.splitlines() if ln.startswith("paper-gap-failure-gradient")]
    assert [r.split()[1] for r in rows] == ["paper", "my_policy:make"]
    monkeypatch.chdir(tmp_path)
    (call,) = [b for b in _fenced(section, "python") if "evaluate(" in b]
    ns: dict = {"__name__": "readme_own_policy"}
    exec(compile(call, "README.md own policy call", "exec"), ns)
    assert ns["result"]["metrics"]["n_seeds"] == 3 and ns["result"]["policy"] == ""
    # the entry-point route: the file's register() makes the name known
    from maglev_gym.evaluation.registry import make_policy, registered_policies

    spec = __import__("importlib.util").util.spec_from_file_location(
        "readme_my_policy", tmp_path / "my_policy.py")
    mod = __import__("importlib.util").util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.register()
    assert "gap-nudge" in registered_policies()
    a, _ = make_policy("gap-nudge").predict(np.array([[0.016, 1.0, 10.0]]))
    b, _ = make_policy("paper").predict(np.array([[0.016, 1.0, 10.0]]))
    assert a[0, 0] == pytest.approx(b[0, 0] + 3.0 * 1e3 / 300.0 * (0.016 - 0.015))
def _project_text_files():
    import subprocess

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(["git", "ls-files", "*.py", "*.md"], cwd=root, capture_output=True,
                         text=True)
    names = out.stdout.split() if out.returncode == 0 else [
        str(p.relative_to(root)) for p in root.rglob("*") if p.suffix in (".py", ".md")]
    return root, [n for n in names if n != "README.md"]


def test_every_model_md_citation_names_an_existing_section():
    """``docs/model.md §n`` in code, tests and docs resolves to a heading of that page."""
    import re

    root, files = _project_text_files()
    heads = set(re.findall(r"^#{2,3} (\d+(?:\.\d+)?)[. ]", (root / "docs/model.md").read_text(),
                           re.M))
    assert {"1", "3", "8", "8.1", "8.4"} <= heads
    cite = re.compile(r"docs/model\.md((?:(?:,| and| to|-)? ?§\d+(?:\.\d+)?)+)")
    cited, missing = set(), []
    for name in files:
        for m in cite.finditer((root / name).read_text(errors="replace")):
            for sec in re.findall(r"§(\d+(?:\.\d+)?)", m.group(1)):
                cited.add(sec)
                if sec not in heads:
                    missing.append(f"{name}: §{sec}")
    assert len(cited) >= 5 and missing == []


def test_nothing_cites_a_document_outside_the_repository():
    import re

    root, files = _project_text_files()
    bad = re.compile(r"spec sections? \d|ems-model\.md|\.\./shared|shared/(?:spec)", re.I)
    hits = [f"{name}:{i + 1}" for name in files
            for i, line in enumerate((root / name).read_text(errors="replace").splitlines())
            if bad.search(line)]
    assert hits == []
