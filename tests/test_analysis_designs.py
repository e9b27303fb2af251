"""``python -m baselines.analysis.designs``: the linear figures of named and filed designs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines.analysis import figures_batch
from baselines.analysis.designs import design_figures, main, table
from baselines.gains import PAPER_GAINS
from baselines.integral import PAPER_I_PATH


def test_named_and_filed_designs_give_the_batch_figures(tmp_path):
    res = design_figures(["paper", "baselines/data/paper_controller.json", "paper-i",
                          str(PAPER_I_PATH)])
    paper, filed, integral, integral_file = res["designs"]
    assert paper["kind"] == filed["kind"] == "cascade"
    assert integral["kind"] == integral_file["kind"] == "integral"
    ref = {k: np.asarray(v).ravel()[0] for k, v in figures_batch([PAPER_GAINS]).items()}
    for k, v in ref.items():
        assert paper["figures"][k] == pytest.approx(float(v), rel=1e-9), k
        assert filed["figures"][k] == pytest.approx(paper["figures"][k], rel=1e-12), k
    assert integral["gains"]["G_I"] > 0 and integral["figures"] == integral_file["figures"]
    stored = json.loads(PAPER_I_PATH.read_text())["linear_figures"]
    for k in ("zddot_rms", "i_rms", "u_noise_rms", "gap_peak", "pm", "inner_crossover_hz"):
        assert integral["figures"][k] == pytest.approx(stored[k], rel=1e-6), k
    text = table({"result": res})
    assert text.count("\n| `") == 4 and "| `paper` | 1164.2 |" in text


def test_cli_writes_json_and_refuses_an_unknown_design(tmp_path, capsys):
    out = tmp_path / "d.json"
    assert main(["paper", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["designs"][0]["design"] == "paper"
    with pytest.raises(SystemExit) as exc:
        main(["no-such-design.json"])
    assert exc.value.code == 2 and "no-such-design.json" in capsys.readouterr().err
