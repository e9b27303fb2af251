"""docs/results.md is exactly what the generator makes of the leaderboard JSON it cites."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from maglev_gym.evaluation.results import LEGEND, ResultsError, main, render

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "results.md"
SOURCE = "docs/leaderboard/leaderboard.json"


def _board() -> dict:
    return json.loads((ROOT / SOURCE).read_text(encoding="utf-8"))


def test_results_page_is_generated_from_the_committed_board():
    text = PAGE.read_text(encoding="utf-8")
    assert f"python -m maglev_gym.evaluation.results {SOURCE} --out docs/results.md" in text
    assert text == render(_board(), SOURCE), (
        "docs/results.md is stale: run python -m maglev_gym.evaluation.results "
        f"{SOURCE} --out docs/results.md")


def test_results_page_holds_every_policy_and_scenario():
    board, text = _board(), PAGE.read_text(encoding="utf-8")
    parts = [p for p in ("catalogue", "test", "ood") if p in board]
    for label in board["policies"]:  # one row in each part's table
        assert len(re.findall(rf"^\| `{re.escape(label)}` \| \d+ \|", text,
                              re.MULTILINE)) == len(parts)
    for sc in board["catalogue_scenarios"]:
        assert f"| `{sc}` |" in text
    assert LEGEND in text and board["provenance"]["command"] in text
    # a mean with its CI and its n, in the board's units (gap_peak in mm)
    paper = board["catalogue"][0]["figures"]["gap_peak"]
    assert f"{paper['mean'] * 1e3:.3g} [{paper['low'] * 1e3:.3g}, {paper['high'] * 1e3:.3g}] " \
           f"(n={paper['n']})" in text


def test_generator_renders_keys_it_does_not_know():
    board = _board()
    board["catalogue"][0]["figures"]["normalised_score"] = {"mean": 0.5, "low": 0.25,
                                                           "high": 0.75, "n": 9}
    board["catalogue"][0]["trained_by"] = "published design"
    board["aggregates"] = {"iqm": {"paper": 0.0}}
    board["ood"] = [dict(board["test"][0], policy="paper")]
    text = render(board, SOURCE)
    assert "normalised_score" in text and "0.5 [0.25, 0.75] (n=9)" in text
    assert "published design" in text and "## Aggregates" in text and "## ood" in text


def test_generator_cli_writes_the_page_and_refuses_other_json(tmp_path, capsys):
    out = tmp_path / "results.md"
    assert main([SOURCE if (Path.cwd() / SOURCE).is_file() else str(ROOT / SOURCE),
                 "--out", str(out)]) == out.read_text(encoding="utf-8")
    bad = tmp_path / "x.json"
    bad.write_text('{"a": 1}')
    with pytest.raises(ResultsError, match="not a leaderboard JSON"):
        render(json.loads(bad.read_text()), str(bad))
    with pytest.raises(SystemExit):
        main([str(bad), "--out", str(out)])
    assert "not a leaderboard JSON" in capsys.readouterr().err
