"""The leaderboard as one HTML page, readable offline: ``leaderboard --out DIR --html``.

:func:`write_html` turns a board (:func:`maglev_gym.evaluation.leaderboard.leaderboard`,
or its ``leaderboard.json``) into ``DIR/index.html``, a single file with no server, no
script and no network access: the plots are PNGs embedded as ``data:`` URIs. It holds

* the overall tables (catalogue, test split): every figure's mean with its 95 % CI and
  the number of episodes behind it, plus any aggregate the board carries
  (``board["aggregates"]``, rendered as given);
* a heat map of survival per catalogue scenario and policy;
* the normalised scores (``board["scores"]``) and a performance profile: for each policy,
  the fraction of catalogue scenarios whose normalised survival exceeds ``tau`` (a board
  without scores: whose survival is at least ``tau``);
* one section per policy: its model card (what trained it, command, seeds, versions, as
  the policy's optional ``card`` attribute gives it), the spec it was run as, and a time
  trace of one fault episode (``paper-gap-failure-gradient``, seed 0) with the onset
  marked.

Only the time traces run anything (one episode per policy); every number comes from the
board.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from maglev_gym.errors import MaglevGymError
from maglev_gym.io import atomic_write_text

__all__ = ["HtmlTargetError", "check_html_target", "build_html", "write_html",
           "TRACE_SCENARIO"]

TRACE_SCENARIO = "paper-gap-failure-gradient"
"""The fault episode each policy's time trace shows (seed 0)."""


class HtmlTargetError(MaglevGymError, NotADirectoryError):
    """The page's folder is an existing file (or ``index.html`` is a folder)."""


def check_html_target(out: str | Path) -> Path:
    """``out`` if ``out/index.html`` can be written there; else :class:`HtmlTargetError`."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise HtmlTargetError(f"--out {str(out)!r} is a file; the HTML page needs a folder "
                              "(it writes index.html into it)")
    if (out / "index.html").is_dir():
        raise HtmlTargetError(f"{str(out / 'index.html')!r} is a folder; the page is a file")
    return out


# ------------------------------------------------------------------------- figures
def _png(fig: Any) -> str:
    """``data:`` URI of a matplotlib figure (PNG), closing the figure."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - matplotlib is in [baselines]
        raise MaglevGymError("the HTML page draws with matplotlib: pip install -c "
                             "constraints.txt -e '.[baselines]'") from exc
    return plt


def _survival_grid(board: dict[str, Any]) -> tuple[list[str], list[str], list[list[float]]]:
    """``(scenarios, policies, survival[scenario][policy])`` (NaN where unknown)."""
    scenarios = list(board.get("catalogue_scenarios", []))
    policies = [row["policy"] for row in board.get("catalogue", [])]
    grid = []
    for sc in scenarios:
        line = []
        for row in board.get("catalogue", []):
            cell = (row.get("per_scenario") or {}).get(sc) or {}
            v = cell.get("survived")
            line.append(float("nan") if v is None else float(v))
        grid.append(line)
    return scenarios, policies, grid


def heatmap(board: dict[str, Any]) -> str | None:
    """Survival per catalogue scenario (rows) and policy (columns), as a ``data:`` URI."""
    scenarios, policies, grid = _survival_grid(board)
    if not scenarios or not policies or all(math.isnan(v) for r in grid for v in r):
        return None
    plt = _pyplot()
    import numpy as np

    a = np.array(grid, dtype=float)
    fig, ax = plt.subplots(figsize=(1.6 + 1.1 * len(policies), 0.8 + 0.27 * len(scenarios)))
    im = ax.imshow(np.ma.masked_invalid(a), vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
    ax.set_xticks(range(len(policies)), policies, rotation=30, ha="right")
    ax.set_yticks(range(len(scenarios)), scenarios, fontsize=8)
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            txt = "n/a" if math.isnan(a[i, j]) else f"{a[i, j]:.2f}"
            ax.text(j, i, txt, ha="center", va="center", fontsize=7)
    fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02, label="survived (fraction of seeds)")
    n = len(board.get("seeds", []))
    ax.set_title(f"Survival per scenario ({n} seed{'s' if n != 1 else ''} each)")
    return _png(fig)


def survival_profile(board: dict[str, Any], taus: Sequence[float] | None = None
                     ) -> dict[str, list[float]]:
    """``{policy: fraction of catalogue scenarios with survival >= tau}`` for each tau
    (default 0.02 .. 1 in steps of 0.02)."""
    scenarios, policies, grid = _survival_grid(board)
    taus = [i / 50 for i in range(1, 51)] if taus is None else list(taus)
    out = {}
    for j, p in enumerate(policies):
        col = [r[j] for r in grid if not math.isnan(r[j])]
        out[p] = [sum(v >= t for v in col) / len(col) if col else float("nan") for t in taus]
    return out


_STYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


def profile_plot(board: dict[str, Any]) -> tuple[str | None, str]:
    """The performance profile as ``(data: URI or None, caption)``.

    A board with normalised scores (``board["scores"]``, the leaderboard's) gives the
    profile of each policy's per-scenario catalogue survival score
    (:func:`~maglev_gym.evaluation.aggregates.performance_profile`, the leaderboard's
    ``profile-catalogue-survived.png``); otherwise the survival profile of
    :func:`survival_profile`.
    """
    summ = ((board.get("scores") or {}).get("catalogue") or {}).get("survived")
    scored = {lab: list(e["task_scores"].values())
              for lab, e in ((summ or {}).get("policies") or {}).items() if e.get("task_scores")}
    if scored:
        from maglev_gym.evaluation.aggregates import PROFILE_TAUS, performance_profile

        taus = list(PROFILE_TAUS)
        curves = {lab: list(performance_profile(v, taus)) for lab, v in scored.items()}
        xlabel = f"normalised survival tau (0: {summ['low']}, 1: {summ['high']})"
        caption = ("Performance profile: the fraction of catalogue scenarios (where the "
                   "references differ) in which a policy's normalised survival exceeds tau "
                   "(higher is better).")
    else:
        taus = [i / 50 for i in range(1, 51)]
        curves = survival_profile(board, taus)
        xlabel = "survival tau (fraction of seeds)"
        caption = ("Survival profile: the fraction of catalogue scenarios in which a policy "
                   "survives at least a fraction tau of the seeds (higher is better).")
    if not curves:
        return None, caption
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    for k, (name, ys) in enumerate(curves.items()):
        ax.plot(taus, ys, _STYLES[k % len(_STYLES)], marker=_MARKERS[k % len(_MARKERS)],
                markevery=max(1, len(taus) // 8) + k % 3, lw=2.2 - 0.25 * (k % 4),
                alpha=0.85, label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction")
    ax.set_ylim(-0.03, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return _png(fig), caption


def trace_plot(record: Any, label: str) -> str:
    """Gap, measured gap and voltage of one episode, the fault onset marked."""
    import numpy as np

    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 4.2), sharex=True)
    t = np.asarray(record.t)
    a1.plot(t, (np.asarray(record.gap) - record.G_o) * 1e3, lw=1.2, label="true gap - G_o")
    if record.obs is not None:
        a1.plot(t, (np.asarray(record.obs)[:, 0] - record.G_o) * 1e3, lw=0.6, alpha=0.6,
                ls="--", label="measured gap - G_o")
    a1.set_ylabel("gap deviation [mm]")
    a2.plot(t, np.asarray(record.voltage), lw=0.8, color="C2")
    a2.set_ylabel("coil voltage [V]")
    a2.set_xlabel("time [s]")
    if record.fault_active is not None:
        on = np.flatnonzero(np.asarray(record.fault_active).any(axis=1))
        if on.size:
            for ax in (a1, a2):
                ax.axvline(t[on[0]], color="k", ls=":", lw=1)
            a1.annotate("fault onset", (t[on[0]], 0), xytext=(4, 4),
                        textcoords="offset points", fontsize=8)
    end = ("survived" if not record.terminated
           else f"lost at {t[-1]:.2f} s ({record.termination_reason})")
    a1.set_title(f"{label} on {record.scenario}, seed {record.seed}: {end}")
    a1.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    return _png(fig)


# --------------------------------------------------------------------------- tables
def _num(v: Any, scale: float = 1.0) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, (int, float)):
        return f"{v * scale:.3g}"
    return html.escape(str(v))


def _figure_cell(fig: Any, scale: float) -> str:
    if not isinstance(fig, dict) or fig.get("mean") is None:
        return "-"
    m = fig["mean"]
    if isinstance(m, float) and not math.isfinite(m):
        return "-"
    n = fig.get("n")
    ci = f" [{_num(fig.get('low'), scale)}, {_num(fig.get('high'), scale)}]"
    return f"{_num(m, scale)}{ci}" + (f" <small>(n={n})</small>" if n is not None else "")


def _columns(rows: list[dict[str, Any]]) -> list[tuple[str, str, float]]:
    """The leaderboard's columns, then any other figure the rows carry."""
    from maglev_gym.evaluation.columns import COLUMNS

    cols = list(COLUMNS)
    known = {k for k, _, _ in cols}
    for row in rows:
        for k in (row.get("figures") or {}):
            if k not in known:
                cols.append((k, k, 1.0))
                known.add(k)
    return cols


_SKIP = {"policy", "figures", "classification", "per_scenario", "episodes", "reference",
         "trained_by"}

PART_TITLES = {"catalogue": "Whole catalogue", "test": "Test split",
               "ood": "Ood split (off-distribution generalisation test)"}
"""Section titles of the board's parts (other parts: their key)."""


def _table(rows: list[dict[str, Any]], part: str) -> str:
    """One part's table: methods, then the references (marked, never ranked); the figures,
    any other key the rows carry, and what trained each policy last."""
    cols = _columns(rows)
    extra = sorted({k for r in rows for k in r if k not in _SKIP})
    head = ["policy", "episodes"] + [h for _, h, _ in cols] + extra + ["trained by"]
    out = [f'<table class="board" id="table-{part}"><thead><tr>'
           + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr></thead><tbody>"]
    ordered = ([r for r in rows if not r.get("reference")]
               + [r for r in rows if r.get("reference")])
    for r in ordered:
        name = str(r["policy"])
        ref = ' <small>(reference)</small>' if r.get("reference") else ""
        cells = [f'<td class="policy"><a href="#policy-{_anchor(name)}">'
                 f"{html.escape(name)}</a>{ref}</td>", f"<td>{_num(r.get('episodes'))}</td>"]
        cells += [f"<td>{_figure_cell((r.get('figures') or {}).get(k), sc)}</td>"
                  for k, _, sc in cols]
        cells += [f"<td>{_value(r.get(k))}</td>" for k in extra]
        cells.append(f'<td class="text">{html.escape(str(r.get("trained_by", "-")))}</td>')
        out.append(f'<tr data-policy="{html.escape(name)}">' + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _value(v: Any) -> str:
    if isinstance(v, dict) and "mean" in v:
        return _figure_cell(v, 1.0)
    if isinstance(v, (dict, list)):
        return f"<code>{html.escape(json.dumps(v, default=str)[:300])}</code>"
    return _num(v)


def _kv(d: dict[str, Any]) -> str:
    rows = []
    for k, v in d.items():
        val = (f"<pre>{html.escape(json.dumps(v, indent=1, default=str))}</pre>"
               if isinstance(v, (dict, list)) else html.escape(str(v)))
        rows.append(f"<tr><th>{html.escape(str(k))}</th><td>{val}</td></tr>")
    return '<table class="kv">' + "".join(rows) + "</table>"


def _anchor(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name)


def _scores(scores: Any) -> str:
    """The normalised scores (:func:`~maglev_gym.evaluation.aggregates.score_summary` per part
    and figure): IQM [95 % CI], the plain mean and the probability of improvement."""
    if not isinstance(scores, dict) or not scores:
        return ""
    out = ['<h2 id="scores">Normalised scores</h2>']
    for part, by_fig in scores.items():
        for fig, summ in (by_fig or {}).items():
            pols = summ.get("policies") or {}
            if not pols:
                continue
            base = summ.get("baseline")
            out.append(f"<h3>{html.escape(PART_TITLES.get(part, part))}: {html.escape(fig)}</h3>"
                       f'<p class="note">Per task <code>{html.escape(str(summ.get("low")))}'
                       f'</code> = 0, <code>{html.escape(str(summ.get("high")))}</code> = 1; '
                       "interquartile mean over tasks with a stratified-bootstrap 95 % CI. "
                       f"Tasks left out (the references do not differ): "
                       f"{html.escape(', '.join(summ.get('left_out') or []) or 'none')}.</p>")
            head = ["policy", "IQM [95 % CI]", "mean", "tasks"]
            if base is not None:
                head.append(f"P(better than {base}) [95 % CI]")
            rows = []
            for lab, e in pols.items():
                iqm = e.get("iqm")
                cells = [f'<td class="policy">{html.escape(lab)}</td>',
                         "<td>-</td>" if iqm is None else
                         f"<td>{iqm:.3f} [{e['low']:.3f}, {e['high']:.3f}]</td>",
                         f"<td>{_num((e.get('mean') or {}).get('estimate'))}</td>",
                         f"<td>{_num(e.get('tasks'))}</td>"]
                if base is not None:
                    pi = e.get("p_improvement")
                    cells.append("<td>-</td>" if not pi else
                                 f"<td>{pi['estimate']:.3f} [{pi['low']:.3f}, "
                                 f"{pi['high']:.3f}]</td>")
                rows.append("<tr>" + "".join(cells) + "</tr>")
            out.append('<table class="board"><thead><tr>'
                       + "".join(f"<th>{html.escape(h)}</th>" for h in head)
                       + "</tr></thead><tbody>" + "".join(rows) + "</tbody></table>")
    return "\n".join(out)


def _aggregates(agg: Any) -> str:
    if agg is None:
        return ""
    body = (_kv({k: v for k, v in agg.items() if k != "profile"}) if isinstance(agg, dict)
            else f"<pre>{html.escape(json.dumps(agg, indent=1, default=str))}</pre>")
    return f"<h2 id=\"aggregates\">Aggregates</h2>\n{body}"


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:1.5em auto;
max-width:1400px;padding:0 1em;color:#1b1b1b;line-height:1.4}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.86em}
th,td{border:1px solid #d0d0d0;padding:.25em .5em;vertical-align:top}
table.board td{text-align:right;white-space:nowrap}table.board td.policy{text-align:left}
table.board td.text{text-align:left;white-space:normal;min-width:22em;font-size:.9em}
table.board th{background:#f2f2f2}table.kv th{text-align:left;background:#f7f7f7}
pre{margin:0;font-size:.85em;white-space:pre-wrap;max-width:900px}
small{color:#666}.note{color:#444;font-size:.9em}img{max-width:100%}
.scroll{overflow-x:auto}code{font-size:.9em}
"""


def build_html(board: dict[str, Any],
               trace: Callable[[str, str], Any] | None = None) -> str:
    """The page (module docstring) as a string.

    Args:
        board: The leaderboard (as written to ``leaderboard.json``).
        trace: ``trace(label, spec) -> EpisodeRecord`` of the policy's fault episode
            (default: :func:`_trace`, a rollout of :data:`TRACE_SCENARIO`, seed 0);
            ``None`` return: no trace for that policy.
    """
    trace = _trace if trace is None else trace
    prov = board.get("provenance") or {}
    title = "maglev-gym leaderboard"
    parts = [f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
             f"<title>{title}</title><style>{_CSS}</style></head><body>",
             f"<h1>{title}</h1>",
             "<p>Fault-tolerant control of a maglev EMS suspension: every policy scored by "
             "the same loop and metrics on the whole scenario catalogue "
             f"({len(board.get('catalogue_scenarios', []))} scenarios x "
             f"{len(board.get('seeds', []))} seeds), on the test split "
             f"({board.get('test_episodes')} episodes)"
             + (f" and on the off-distribution ood split ({board.get('ood_episodes')} "
                "episodes)" if board.get("ood") else "")
             + ". References (never ranked) read the ground truth: they bound what a "
             "detector could reach.</p>"]
    if prov.get("command"):
        parts.append(f"<p>Made by <code>{html.escape(prov['command'])}</code></p>")
    parts.append('<p class="note">Cells: mean [95 % CI across episodes] (n = episodes '
                 "behind the mean; Wilson interval for fractions, Student-t for means). "
                 "<code>-</code>: the figure does not exist (no detector, no faulty "
                 "episode).</p>")
    for part, name in PART_TITLES.items():
        if board.get(part):
            parts.append(f"<h2 id=\"{part}\">{name}</h2><div class=\"scroll\">"
                         f"{_table(board[part], part)}</div>")
    for key in board:
        if key not in PART_TITLES and isinstance(board[key], list) and board[key] \
                and all(isinstance(r, dict) and "figures" in r for r in board[key]):
            parts.append(f"<h2 id=\"{_anchor(key)}\">{html.escape(key)}</h2>"
                         f"<div class=\"scroll\">{_table(board[key], key)}</div>")
    parts.append(_scores(board.get("scores")))
    parts.append(_aggregates(board.get("aggregates")))
    hm = heatmap(board)
    if hm:
        parts.append('<h2 id="heatmap">Survival per scenario</h2>'
                     f'<img alt="survival heat map" src="{hm}">')
    prof, caption = profile_plot(board)
    if prof:
        parts.append(f'<h2 id="profile">Performance profile</h2><p>{html.escape(caption)}</p>'
                     f'<img alt="performance profile" src="{prof}">')
    parts.append("<h2 id=\"policies\">Policies</h2>")
    cards = board.get("cards") or {}
    for label, spec in zip(board.get("policies", []), board.get("specs", []), strict=False):
        parts.append(f"<h3 id=\"policy-{_anchor(label)}\">{html.escape(label)}</h3>")
        row = next((r for r in board.get("catalogue", []) if r.get("policy") == label), {})
        info = {"spec (--policy)": spec, "trained by": row.get("trained_by", "-"),
                "seeds (catalogue)": _seed_range(board),
                "test episodes": board.get("test_episodes")}
        parts.append(_kv(info))
        card = cards.get(label)
        if card:
            parts.append("<p>Model card (what trained it):</p>" + _kv(card))
        else:
            parts.append('<p class="note">No model card: the policy carries none (a '
                         "published or hand-designed controller, or a user policy).</p>")
        rec = trace(label, spec)
        if rec is not None:
            parts.append(f'<img alt="time trace of {html.escape(label)}" '
                         f'src="{trace_plot(rec, label)}">')
    if prov.get("versions") or prov.get("commit"):
        parts.append("<h2 id=\"provenance\">Versions</h2>"
                     + _kv({**(prov.get("versions") or {}),
                            **({"commit": prov["commit"]} if prov.get("commit") else {})}))
    parts.append("</body></html>")
    return "\n".join(p for p in parts if p)


def _seed_range(board: dict[str, Any]) -> str:
    seeds = board.get("seeds") or []
    return f"{seeds[0]}..{seeds[-1]}" if seeds else "-"


def _trace(label: str, spec: str) -> Any:
    from maglev_gym.evaluation.registry import make_policy
    from maglev_gym.evaluation.rollout import rollout

    return rollout(make_policy(spec), TRACE_SCENARIO, 0)


def write_html(board: dict[str, Any], path: str | Path,
               trace: Callable[[str, str], Any] | None = None) -> Path:
    """Write :func:`build_html` to ``path`` (atomically); returns the path.

    Raises:
        HtmlTargetError: ``path``'s folder is a file, or ``path`` is a folder.
    """
    path = Path(path)
    check_html_target(path.parent)
    if path.is_dir():
        raise HtmlTargetError(f"{str(path)!r} is a folder; the page is a file")
    atomic_write_text(path, build_html(board, trace))
    return path
