"""docs/speed.md is what benchmarks/speed_results.py renders from the committed results."""

from __future__ import annotations

import importlib.util
import json
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _speed_results():
    spec = importlib.util.spec_from_file_location(
        "speed_results", ROOT / "benchmarks" / "speed_results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_results_are_tracked_by_git():
    files = sorted((ROOT / "benchmarks" / "results").glob("*.json"))
    assert files, "no benchmark results under benchmarks/results/"
    if not (ROOT / ".git").exists():
        return
    rel = [str(p.relative_to(ROOT)) for p in files]
    ignored = subprocess.run(["git", "check-ignore", *rel], cwd=ROOT,
                             capture_output=True, text=True).stdout.split()
    assert ignored == [], f"ignored by git (docs/speed.md would cite uncommitted files): {ignored}"


def test_page_equals_rendered_results():
    sr = _speed_results()
    assert sr.PAGE.read_text() == sr.render(sr.RESULTS)
    assert sr.main(["--check"]) == 0


def test_check_fails_when_a_result_changes(tmp_path):
    sr = _speed_results()
    res = tmp_path / "results"
    res.mkdir()
    for p in sr.RESULTS.glob("*.json"):
        (res / p.name).write_text(p.read_text())
    page = tmp_path / "speed.md"
    assert sr.main(["--results", str(res), "--out", str(page)]) == 0
    assert sr.main(["--results", str(res), "--out", str(page), "--check"]) == 0
    first = sorted(res.glob("*.json"))[0]
    doc = json.loads(first.read_text())
    doc["figures"][0]["value"] = doc["figures"][0]["value"] * 2 + 1
    first.write_text(json.dumps(doc))
    assert sr.main(["--results", str(res), "--out", str(page), "--check"]) == 1
