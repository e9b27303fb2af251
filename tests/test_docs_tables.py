"""Result tables in docs/ are generated blocks equal to what their renderers make of the
committed result files, and no table of measured figures sits outside one."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import pytest

from maglev_gym import docs_tables as dt

ROOT = Path(__file__).resolve().parents[1]

WHOLE_PAGES = {
    "results.md": "the whole page is generated (tests/test_results_page.py)",
    "speed.md": "the whole page is generated (tests/test_speed_page.py)",
}
"""Pages written whole by their own generator, checked by their own tests."""

_NUM = re.compile(r"^\**[x×]?[-+−]?(\d[\d,]*(\.\d+)?|\.\d+)(e[-+]?\d+)?k?\**"
                  r"( ?(%|ms|s|mm|V|Hz|M|x|h|min))?\**(\s*\(.*\))?$|^\**\d+ ?/ ?\d+\**$")
_RANGE = re.compile(r"\d+(\.\d+)?\s*(-|\.\.)\s*\d+(\.\d+)?")
_DEC = re.compile(r"\d\.\d")


def _tables(text: str):
    """``(line number, lines)`` of every Markdown table in ``text``."""
    lines = text.split("\n")
    i = 0
    while i < len(lines):
        if (lines[i].startswith("|") and i + 1 < len(lines)
                and re.match(r"^\|[\s:|-]+\|$", lines[i + 1].strip())):
            j = i + 2
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            yield i + 1, lines[i:j]
            i = j
        else:
            i += 1


def _measured(table: list[str]) -> bool:
    """A table whose cells are mostly figures: bare numbers, or text around decimal
    numbers that are not ranges (a parameter table's ``0.5-1.0`` is a range)."""
    cells = [c.strip() for row in table[2:] for c in row.strip().strip("|").split("|")]
    cells = [c for c in cells if c]
    if len(cells) < 4:
        return False
    bare = sum(bool(_NUM.match(c)) for c in cells) / len(cells)
    dec = sum(bool(_DEC.search(_RANGE.sub("", c))) for c in cells) / len(cells)
    return bare >= 0.4 or dec >= 0.4


def _outside_blocks(text: str) -> str:
    """``text`` with every generated block's body blanked (line numbers kept)."""
    out, pos = [], 0
    for b in dt.blocks(text):
        out += [text[pos:b.start], "\n" * text[b.start:b.end].count("\n")]
        pos = b.end
    return "".join(out) + text[pos:]


def test_every_generated_block_equals_what_its_renderer_gives():
    pages = [p for p in dt.pages() if dt.blocks(p.read_text(encoding="utf-8"))]
    assert {p.name for p in pages} >= {"fdi.md", "rl.md", "scaling.md"}
    for p in pages:
        text = p.read_text(encoding="utf-8")
        assert dt.fill(text, where=str(p)) == text, (
            f"{p} is stale: run python -m maglev_gym.docs_tables")
    assert dt.main(["--check"]) == 0


def test_no_table_of_measured_figures_outside_a_generated_block():
    found = []
    for p in dt.pages():
        if p.name in WHOLE_PAGES:
            continue
        for line, table in _tables(_outside_blocks(p.read_text(encoding="utf-8"))):
            if _measured(table):
                found.append(f"{p.relative_to(ROOT)}:{line}: {table[0][:70]}")
    assert not found, "tables of measured figures outside generated blocks:\n" + "\n".join(found)


def test_the_detector_flags_a_hand_copied_table_and_spares_a_parameter_table():
    copied = ["| method | detection | delay |", "| --- | ---: | ---: |",
              "| voting | 0.961 | 5 ms |", "| learned | 0.998 | 6.5 ms |"]
    spec = ["| what | train | test |", "| --- | --- | --- |",
            "| severity | 0.5-1.0 and 1.5-2.0 | 1.0-1.5 |", "| onset [s] | 0.5-2.0 | 2.0-3.0 |"]
    assert _measured(copied)
    assert not _measured(spec)
    page = "x\n" + "\n".join(copied) + "\n"
    assert [line for line, t in _tables(_outside_blocks(page)) if _measured(t)] == [2]


def test_result_files_are_records_with_their_command_and_no_date():
    files = sorted((ROOT / dt.DATA).glob("*.json"))
    assert files
    iso_date = re.compile(r"20\d\d-\d\d-\d\d")
    for f in files:
        rec = json.loads(f.read_text(encoding="utf-8"))
        assert rec["name"] == f.stem
        assert rec["command"].startswith("python ") and "{out}" not in rec["command"]
        assert rec["refresh"].startswith(f"python -m maglev_gym.docs_tables record {dt.DATA}/"
                                         f"{f.name} ")
        assert rec["refresh"].split(" -- ", 1)[1].replace("{out}", f"{dt.DATA}/{f.name}") \
            == rec["command"]
        assert rec["provenance"]["versions"]["maglev-gym"]
        assert "date" not in rec["provenance"]
        assert not iso_date.search(json.dumps(rec["provenance"])), f.name


# --- the mechanism, on a page and records of its own --------------------------------------

def _evaluation(methods: dict[str, dict]) -> dict:
    return {"split": "test", "episodes": 3, "methods": methods}


def _method(det: float, first: float, auc: float) -> dict:
    fig = {"faulty_episodes": 2, "detection_rate": det, "correct_diagnosis_rate": first,
           "correct_diagnosis_rate_final": first, "correct_type_rate": None,
           "false_alarm_events": 0, "fault_free_hours": 0.5,
           "false_alarms_per_hour_upper95": 7.4, "detection_delay_median": 0.005,
           "detection_delay_p90": 0.3}
    return {**fig, "roc": {"auc": auc}, "by_fault": {"bias-gap": dict(fig)}}


def _site(tmp_path: Path, methods: dict[str, dict]) -> Path:
    (tmp_path / "docs" / "data").mkdir(parents=True)
    (tmp_path / "docs" / "data" / "ev.json").write_text(json.dumps(
        {"command": "python -m training.fdi evaluate --json docs/data/ev.json",
         "result": _evaluation(methods)}))
    page = tmp_path / "docs" / "page.md"
    page.write_text("Intro.\n\n<!-- generated: methods (from docs/data/ev.json by "
                    "training.fdi.tables:methods) -->\nstale\n<!-- end generated: methods -->\n"
                    "\nOutro.\n")
    return page


def test_fill_renders_each_method_of_the_json_and_check_sees_a_change(tmp_path):
    page = _site(tmp_path, {"voting": _method(0.9, 0.3, 0.94), "mlp:shipped": _method(1, 1, .99)})
    assert dt.fill_pages(tmp_path, check=True, files=[page]) == [page]
    assert dt.fill_pages(tmp_path, files=[page]) == [page]
    text = page.read_text()
    assert text.startswith("Intro.\n") and text.endswith("\nOutro.\n") and "stale" not in text
    assert "| voting FDI | 0.900 | 0.300 |" in text and "| `mlp:shipped` | 1.000 |" in text
    assert "written by `python -m training.fdi evaluate --json docs/data/ev.json`" in text
    assert dt.fill_pages(tmp_path, check=True, files=[page]) == []
    # a new method in the JSON is a new row; a changed figure changes the page
    rec = json.loads((tmp_path / "docs/data/ev.json").read_text())
    rec["result"]["methods"]["cusum"] = _method(0.8, 0.5, 0.9)
    (tmp_path / "docs/data/ev.json").write_text(json.dumps(rec))
    assert dt.fill_pages(tmp_path, check=True, files=[page]) == [page]
    dt.fill_pages(tmp_path, files=[page])
    assert "| `cusum` | 0.800 | 0.500 |" in page.read_text()


def test_malformed_blocks_and_sources_are_typed_errors(tmp_path):
    with pytest.raises(dt.DocsTablesError, match="has no '<!-- end generated: a -->'"):
        dt.blocks("<!-- generated: a (from x.json by m:f) -->\nbody\n")
    with pytest.raises(dt.DocsTablesError, match="malformed"):
        dt.blocks("<!-- generated: a from x.json -->\n<!-- end generated: a -->\n")
    two = "<!-- generated: a (from x.json by m:f) -->\n<!-- end generated: a -->\n"
    with pytest.raises(dt.DocsTablesError, match="used twice"):
        dt.blocks(two * 2)
    page = _site(tmp_path, {"voting": _method(0.9, 0.3, 0.94)})
    page.write_text(page.read_text().replace("training.fdi.tables:methods",
                                             "training.fdi.tables:no_such_renderer"))
    with pytest.raises(dt.DocsTablesError, match="no_such_renderer"):
        dt.fill_pages(tmp_path, files=[page])
    with pytest.raises(dt.DocsTablesError, match="matches no file"):
        dt.load_source("docs/data/none-*.json", tmp_path)
    with pytest.raises(dt.DocsTablesError, match="missing.json"):
        dt.load_source("docs/data/missing.json", tmp_path)


_WRITER = "import json, sys; json.dump({'value': float(sys.argv[1])}, open(sys.argv[2], 'w'))"


def test_record_keeps_the_commands_json_with_its_command_and_provenance(tmp_path):
    path = tmp_path / "docs" / "data" / "tiny.json"
    cmd = f"python -c {json.dumps(_WRITER)} 2.5 {{out}}"
    rec = dt.record(path, cmd, setup=[f"python -c {json.dumps('print(1)')}"], root=tmp_path)
    on_disk = json.loads(path.read_text())
    assert on_disk == json.loads(json.dumps(rec))
    assert rec["result"] == {"value": 2.5}
    assert rec["command"] == cmd.replace("{out}", "docs/data/tiny.json")
    assert rec["refresh"].startswith("python -m maglev_gym.docs_tables record "
                                     "docs/data/tiny.json --setup ")
    assert set(rec["wall_s"]) == {"setup", "command"} and len(rec["wall_s"]["setup"]) == 1
    assert "date" not in rec["provenance"] and rec["provenance"]["versions"]["numpy"]
    assert list(path.parent.glob(".*")) == []  # no temporary file left
    # rerun runs the same commands again
    again = dt.rerun("docs/data/tiny.json", tmp_path)
    assert again["result"] == rec["result"] and again["refresh"] == rec["refresh"]


def test_record_refuses_a_command_without_out_and_reports_a_failing_one(tmp_path):
    with pytest.raises(dt.DocsTablesError, match=r"\{out\}"):
        dt.record(tmp_path / "a.json", "python -c pass", root=tmp_path)
    with pytest.raises(dt.DocsTablesError, match="exited with 3"):
        dt.record(tmp_path / "a.json", "python -c 'raise SystemExit(3)' {out}", root=tmp_path)
    with pytest.raises(dt.DocsTablesError, match="wrote no JSON"):
        dt.record(tmp_path / "a.json", "python -c pass {out}", root=tmp_path)
    assert not (tmp_path / "a.json").exists()


def test_record_command_line_joins_the_command_after_the_separator(tmp_path, monkeypatch):
    seen = {}
    monkeypatch.setattr(dt, "record", lambda path, cmd, setup: seen.update(
        path=path, cmd=cmd, setup=setup))
    assert dt.main(["record", "docs/data/x.json", "--setup", "python -c pass", "--",
                    "python", "bench.py", "--result", "", "--json", "{out}"]) == 0
    assert seen == {"path": "docs/data/x.json", "setup": ["python -c pass"],
                    "cmd": "python bench.py --result '' --json {out}"}


# --- renderers ------------------------------------------------------------------------------

def test_robustness_render_gives_differing_cases_per_policy_and_common_ones_once():
    from baselines.fdi.robustness import render

    same = {"n": 10, "survived": 10, "false_alarm_episodes": 0, "isolated": {"gap": 10}}
    worse = {"n": 10, "survived": 7, "false_alarm_episodes": 0, "isolated": {"current": 7,
                                                                             "flux": 3}}
    data = {"seeds": 10, "policies": ["paper-ftc", "clf-ftc"], "cases": [
        {"case": "a", "results": {"paper-ftc": same, "clf-ftc": same}},
        {"case": "b", "results": {"paper-ftc": same, "clf-ftc": worse}}]}
    text = render({"result": data})
    assert "| `b` | 10 / 10 | 0 | gap: 10 | - | 7 / 10 | 0 | current: 7, flux: 3 | - |" in text
    assert "give the same figures (1)" in text and "| `a` | 10 / 10 | 0 | gap: 10 | - |" in text
    assert "`a` | 10 / 10 | 0 | gap: 10 | - | 10" not in text


def test_rl_models_table_has_a_row_per_shipped_card():
    from training.rl.tables import models

    cards = dt.load_source("training/rl/models/*/card.json")
    text = models(cards)
    for c in cards.values():
        row = next(r for r in text.splitlines() if r.startswith(f"| `{c['name']}` |"))
        assert f"{c['test']['survived']:.2f} / {c['test']['zddot_rms']:.3f}" in row
    broken = copy.deepcopy(next(iter(cards.values())))
    broken["test"] = {}
    assert "- / - (-)" in models({"x": broken})


def test_cli_check_exit_codes(tmp_path, monkeypatch, capsys):
    page = _site(tmp_path, {"voting": _method(0.9, 0.3, 0.94)})
    monkeypatch.setattr(dt, "ROOT", tmp_path)
    assert dt.main(["--check", str(page)]) == 1
    assert "differs" in capsys.readouterr().out
    assert dt.main([str(page)]) == 0
    assert dt.main(["--check", str(page)]) == 0
    page.write_text("<!-- generated: x (from docs/data/nothing.json by m:f) -->\n"
                    "<!-- end generated: x -->\n")
    assert dt.main(["--check", str(page)]) == 2
    assert "nothing.json" in capsys.readouterr().err



def test_rl_goals_table_reads_met_and_missed_from_the_figures():
    from training.rl.tables import goals

    def g(policy, z, worse):
        cat = [{"scenario": "nominal-rough", "policy": 1.0, "baseline": 1.0},
               {"scenario": "noise-flux", "policy": 0.9 if worse else 1.0, "baseline": 0.95}]
        return {"result": {
            "policy": policy, "baseline": "paper-ftc", "seeds": 20,
            "ride": {"zddot_rms": z, "baseline_zddot_rms": 0.372, "goal_le_0.30": z <= 0.3,
                     "seeds_lower_than_baseline": 20},
            "table1": {"gradient_gap_rms_max": 3.5e-3, "gradient_gap_peak_max": 7.05e-3,
                       "gradient_gap_peak_mean": 6.7e-3, "u_peak_max": 178.0},
            "catalogue": cat,
            "robustness": [{"scenario": f"s{i}", "policy": p, "baseline": 0.0}
                           for i, p in enumerate((1.0, 1.0, 0.95))]}}

    text = goals({"a.json": g("a", 0.311, False), "b.json": g("b", 0.234, True)})
    rows = {r.split(" | ")[0].lstrip("| "): r for r in text.splitlines() if r.startswith("| ")}
    ride = next(v for k, v in rows.items() if k.startswith("`nominal-rough` zddot_rms"))
    assert "**missed**: 0.311 (baseline 0.372, -16 %)" in ride and "met: 0.234" in ride
    cat = next(v for k, v in rows.items() if k.startswith("catalogue survival"))
    assert "met: equal or higher on all 2" in cat
    assert "**missed**: `noise-flux` 0.90 against 0.95" in cat
    rob = next(v for k, v in rows.items() if k.startswith("+10 % payload"))
    assert rob.count("met: 100 % / 100 % / 95 %") == 2
