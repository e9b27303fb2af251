"""``docs/results.md`` from a leaderboard JSON: the one generator of the results page.

Usage::

    python -m maglev_gym.evaluation.results docs/leaderboard/leaderboard.json \\
        --out docs/results.md

:func:`render` is a pure function of the board (no clock, no machine): the page cites the
JSON it was made from and the command that made that JSON, then gives the overall tables
(every figure's mean, its 95 % CI and the episodes behind it), the aggregates the board
carries, survival per catalogue scenario and the package versions. Keys it does not know
(another figure in a row, another per-policy field, another part, aggregates) are rendered
as given, so a richer board needs no change here. A test checks that the committed page
equals ``render`` of the committed JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from maglev_gym.errors import MaglevGymError
from maglev_gym.io import atomic_write_text, read_json_object

__all__ = ["ResultsError", "render", "main", "LEGEND"]

LEGEND = ("Cells: mean [95 % CI across episodes] (n: episodes behind the mean; Wilson interval "
          "for fractions, Student-t for means). `-`: the figure does not exist (no detector, "
          "no faulty episode).")


class ResultsError(MaglevGymError, ValueError):
    """The file is not a leaderboard JSON."""


def _fmt(v: Any, scale: float = 1.0) -> str:
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
        return "-" if v is None else str(v)
    if not math.isfinite(v):
        return "-"
    return f"{v * scale:.3g}"


def _cell(fig: Any, scale: float) -> str:
    if not isinstance(fig, dict):
        return _fmt(fig, scale)
    if fig.get("mean") is None or (isinstance(fig["mean"], float)
                                   and not math.isfinite(fig["mean"])):
        return "-"
    out = f"{_fmt(fig['mean'], scale)} [{_fmt(fig.get('low'), scale)}, " \
          f"{_fmt(fig.get('high'), scale)}]"
    return out + (f" (n={fig['n']})" if fig.get("n") is not None else "")


def _plain(v: Any) -> str:
    if isinstance(v, dict) and "mean" in v:
        return _cell(v, 1.0)
    if isinstance(v, (dict, list)):
        return "`" + json.dumps(v, default=str).replace("|", "\\|") + "`"
    return _fmt(v) if isinstance(v, (int, float)) or v is None else str(v).replace("|", "\\|")


_ROW_SKIP = {"policy", "figures", "classification", "per_scenario", "episodes"}


def _part_table(rows: list[dict[str, Any]]) -> list[str]:
    from maglev_gym.evaluation.columns import COLUMNS

    cols = list(COLUMNS)
    known = {k for k, _, _ in cols}
    for r in rows:
        for k in r.get("figures") or {}:
            if k not in known:
                cols.append((k, k, 1.0))
                known.add(k)
    extra = sorted({k for r in rows for k in r if k not in _ROW_SKIP})
    head = ["policy", "episodes", *extra, *(h for _, h, _ in cols), "missed detections"]
    lines = ["| " + " | ".join(head) + " |",
             "| --- | ---: |" + " --- |" * len(extra) + " ---: |" * (len(cols) + 1)]
    for r in rows:
        cls = r.get("classification")
        dd = cls.get("detection_delay") if isinstance(cls, dict) else None
        missed = "-" if not isinstance(dd, dict) else f"{dd.get('missed')} / {dd.get('episodes')}"
        cells = [f"`{r['policy']}`", _fmt(r.get("episodes"))]
        cells += [_plain(r.get(k)) for k in extra]
        cells += [_cell((r.get("figures") or {}).get(k), sc) for k, _, sc in cols]
        lines.append("| " + " | ".join(cells + [missed]) + " |")
    return lines


def _kv_table(d: dict[str, Any]) -> list[str]:
    return ["| key | value |", "| --- | --- |"] + [f"| {k} | {_plain(v)} |" for k, v in d.items()]


def _scenario_table(board: dict[str, Any]) -> list[str]:
    rows = board.get("catalogue") or []
    if not any(r.get("per_scenario") for r in rows):
        return []
    head = ["scenario", *(f"`{r['policy']}`" for r in rows)]
    lines = [f"Fraction of the {len(board.get('seeds', []))} seeds that survive each scenario.",
             "", "| " + " | ".join(head) + " |", "| --- |" + " ---: |" * len(rows)]
    for sc in board.get("catalogue_scenarios", []):
        cells = [f"`{sc}`"]
        for r in rows:
            cell = (r.get("per_scenario") or {}).get(sc) or {}
            cells.append(_fmt(cell.get("survived")))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def render(board: dict[str, Any], source: str) -> str:
    """The results page for ``board``, citing ``source`` (the JSON's path as given).

    Raises:
        ResultsError: ``board`` lacks the leaderboard's ``policies`` or ``catalogue``.
    """
    for key in ("policies", "catalogue"):
        if key not in board:
            raise ResultsError(f"{source!r} is not a leaderboard JSON: no {key!r} key "
                               f"(keys: {sorted(board)})")
    prov = board.get("provenance") or {}
    rel = os.path.basename(source) if source else source
    out = ["# Results", "",
           "<!-- Generated: python -m maglev_gym.evaluation.results "
           f"{source} --out docs/results.md. Do not edit by hand. -->", "",
           f"Every figure on this page comes from [`{source}`]({_link(source)}). "
           "It was made by:", "", "```bash", prov.get("command", "(command not recorded)"),
           "```", "",
           "and this page from it by:", "", "```bash",
           f"python -m maglev_gym.evaluation.results {source} --out docs/results.md", "```", "",
           "The same board as a page to browse offline (heat map, performance profile, model "
           f"cards, time traces): [`index.html`]({_link(_sibling(source, 'index.html'))}), "
           f"written beside `{rel}` by `--html`.", "", LEGEND, ""]
    parts = [("catalogue", f"Whole catalogue ({len(board.get('catalogue_scenarios', []))} "
                           f"scenarios x {len(board.get('seeds', []))} seeds)"),
             ("test", f"Test split ({board.get('test_episodes')} episodes)")]
    parts += [(k, k) for k, v in board.items()
              if k not in ("catalogue", "test") and isinstance(v, list) and v
              and all(isinstance(r, dict) and "figures" in r for r in v)]
    for key, title in parts:
        if board.get(key):
            out += [f"## {title}", "", *_part_table(board[key]), ""]
    agg = board.get("aggregates")
    if agg is not None:
        out += ["## Aggregates", ""]
        out += _kv_table(agg) if isinstance(agg, dict) else [f"`{json.dumps(agg)}`"]
        out.append("")
    sc = _scenario_table(board)
    if sc:
        out += ["## Survival per catalogue scenario", "", *sc, ""]
    cards = {k: v for k, v in (board.get("cards") or {}).items() if v}
    if cards:
        out += ["## What trained the learned policies", "",
                "| policy | trained by |", "| --- | --- |"]
        for k, v in cards.items():
            cmd = v.get("command") or v.get("train_command") or "-"
            out.append(f"| `{k}` | `{cmd}` |")
        out.append("")
    if prov.get("versions"):
        out += ["## Versions", "", *_kv_table(prov["versions"]), ""]
    return "\n".join(out).rstrip() + "\n"


def _sibling(source: str, name: str) -> str:
    s = source.replace(os.sep, "/")
    return s.rsplit("/", 1)[0] + "/" + name if "/" in s else name


def _link(source: str) -> str:
    """``source`` relative to ``docs/`` (where the page lives), for a Markdown link."""
    s = source.replace(os.sep, "/")
    if s.startswith("/"):
        return s
    return s[len("docs/"):] if s.startswith("docs/") else "../" + s


def main(argv: Sequence[str] | None = None) -> str:
    """``python -m maglev_gym.evaluation.results JSON --out MD`` (module docstring)."""
    p = argparse.ArgumentParser(
        prog="python -m maglev_gym.evaluation.results",
        description="Write the results page (Markdown) from a leaderboard JSON.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("board", metavar="JSON", help="leaderboard.json (python -m "
                                                   "maglev_gym.leaderboard --out DIR)")
    p.add_argument("--out", default="docs/results.md", metavar="MD", help="page to write")
    args = p.parse_args(argv)
    try:
        board = read_json_object(Path(args.board), "leaderboard JSON", ResultsError)
        text = render(board, args.board)
    except ResultsError as exc:
        p.error(str(exc))
    atomic_write_text(Path(args.out), text)
    print(f"wrote {args.out} from {args.board}")
    return text


if __name__ == "__main__":
    main()
