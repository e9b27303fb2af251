"""Plots stay readable: overlapping lines stay visible, legends sit off the data, and the
plots say which runs they add beyond the evaluated scenarios."""

from __future__ import annotations

import pytest

from maglev_gym.evaluation import plots
from maglev_gym.evaluation.registry import make_policy
from maglev_gym.evaluation.rollout import rollout


@pytest.fixture(scope="module")
def record():
    return rollout(make_policy("paper"), "nominal-gradient", 0)


def test_identical_responses_stay_distinguishable(record, tmp_path, monkeypatch):
    figs = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path: figs.append(fig) or path)
    # two policies with the very same response, as paper and paper-ftc fault-free
    plots.plot_deterministic({"paper": record, "paper-ftc": record}, tmp_path / "d.png")
    (fig,) = figs
    top = fig.axes[0]
    a, b = top.get_lines()[:2]
    assert (a.get_linestyle(), a.get_linewidth()) != (b.get_linestyle(), b.get_linewidth())
    assert b.get_zorder() > a.get_zorder() and b.get_linewidth() < a.get_linewidth()
    # the legend is outside the axes (anchored right of them), not on the traces
    legend = top.get_legend()
    fig.canvas.draw()
    box = legend.get_window_extent()
    assert box.x0 >= top.get_window_extent().x1
    assert "fault-free reference" in top.get_title()


def test_make_plots_names_the_runs_it_adds(record, tmp_path):
    _, notes = plots.make_plots(["paper"], lambda label, sc: record, tmp_path,
                                evaluated=["bias-gap"])
    (note,) = [n for n in notes if "add their own" in n]
    assert "nominal-gradient, nominal-rough: fault-free references" in note
    _, notes = plots.make_plots(["paper"], lambda label, sc: record, tmp_path,
                                evaluated=list(plots.REFERENCE_SCENARIOS))
    assert not [n for n in notes if "add their own" in n]
