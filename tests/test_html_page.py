"""The leaderboard page renders in a real browser (headless Chromium), offline.

The page is built from the committed leaderboard JSON (docs/leaderboard/leaderboard.json);
one policy's time trace runs a real episode. Chromium opens the file with no network and
its rendered DOM must hold a table row per policy in both parts, the heat map, the profile
and a section per policy; a screenshot must be a real PNG of the page.
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
from pathlib import Path

import pytest

from maglev_gym.evaluation.html import (
    HtmlTargetError,
    build_html,
    check_html_target,
    survival_profile,
    write_html,
)
from maglev_gym.evaluation.leaderboard import main as leaderboard_main

BOARD = Path(__file__).resolve().parents[1] / "docs" / "leaderboard" / "leaderboard.json"
CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(n)), None)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def board():
    return json.loads(BOARD.read_text())


@pytest.fixture(scope="module")
def page(board, tmp_path_factory):
    from maglev_gym.evaluation.html import _trace

    first = board["policies"][0]
    out = tmp_path_factory.mktemp("page") / "index.html"
    write_html(board, out, trace=lambda label, spec: _trace(label, spec) if label == first
               else None)
    return out


def _chromium(args, tmp_path):
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", *args],
                          capture_output=True, text=True, timeout=120)


def test_page_is_self_contained(page, board):
    text = page.read_text()
    # no fetch of anything: every src is a data: URI, no script, no stylesheet link
    assert re.findall(r'src="(?!data:)', text) == []
    assert "<script" not in text and "<link" not in text and "http://" not in text
    assert len(text) < 3_000_000
    assert text.count("data:image/png;base64,") == 3  # heat map, profile, one trace
    for label in board["policies"]:
        assert 'id="policy-' in text and f'data-policy="{label}"' in text


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium installed (Debian: apt-get install "
                                             "chromium); the page is not checked in a browser")
def test_page_renders_in_headless_chromium(page, board, tmp_path):
    dom = _chromium(["--dump-dom", page.as_uri()], tmp_path)
    assert dom.returncode == 0, dom.stderr[-2000:]
    html = dom.stdout
    parts = [p for p in ("catalogue", "test", "ood") if p in board]
    assert parts[:2] == ["catalogue", "test"]
    for part in parts:  # every policy's row, the references' too
        table = html.split(f'id="table-{part}"', 1)[1].split("</table>", 1)[0]
        rows = re.findall(r'<tr data-policy="([^"]+)"', table)
        assert rows == ([r["policy"] for r in board[part] if not r.get("reference")]
                        + [r["policy"] for r in board[part] if r.get("reference")])
        assert set(board["policies"]) <= set(rows)
    assert 'alt="survival heat map"' in html and 'alt="performance profile"' in html
    assert 'id="scores"' in html and "IQM [95 % CI]" in html  # the normalised scores
    for label in board["policies"]:
        assert f">{label}</h3>" in html
    shot = tmp_path / "shot.png"
    res = _chromium(["--window-size=1280,2400", f"--screenshot={shot}", page.as_uri()],
                    tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    head = shot.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", head[16:24]) == (1280, 2400)
    assert shot.stat().st_size > 50_000  # a rendered page, not a blank one


def test_survival_profile_counts_scenarios(board):
    prof = survival_profile(board, [0.5, 1.0])
    for row in board["catalogue"]:
        surv = [v["survived"] for v in row["per_scenario"].values()]
        assert prof[row["policy"]] == [sum(s >= 0.5 for s in surv) / len(surv),
                                       sum(s >= 1.0 for s in surv) / len(surv)]


def test_page_renders_extra_keys(board):
    rich = json.loads(json.dumps(board))
    rich["catalogue"][0]["figures"]["normalised_score"] = {"mean": 0.25, "low": 0.1,
                                                           "high": 0.4, "n": 7}
    rich["catalogue"][0]["trained_by"] = "NSGA-II"
    rich["aggregates"] = {"iqm": {"paper": 0.0}}
    text = build_html(rich, trace=lambda label, spec: None)
    assert "normalised_score" in text and "0.25 [0.1, 0.4]" in text and "NSGA-II" in text
    assert "Aggregates" in text and "iqm" in text


def test_html_target_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "board"
    f.write_text("x")
    with pytest.raises(HtmlTargetError, match="is a file"):
        check_html_target(f)
    with pytest.raises(SystemExit) as exc:
        leaderboard_main(["--policy", "paper", "--out", str(f), "--html"])
    assert exc.value.code == 2 and str(f) in capsys.readouterr().err
