"""Tables of ``python -m maglev_gym.evaluate --json`` results, for generated docs blocks.

Each function takes the evaluate JSON (a list of result entries) or a
:mod:`maglev_gym.docs_tables` record of it and returns Markdown; policies and scenarios are
those the file holds, in its order.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["survival", "figures"]


def _entries(data: Any) -> list[dict[str, Any]]:
    return data["result"] if isinstance(data, dict) else data


def _f(v: Any, fmt: str) -> str:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "-"
    return format(v, fmt)


def survival(data: Any) -> str:
    """Survival per scenario (rows) and policy (columns)."""
    entries = _entries(data)
    pols = list(dict.fromkeys(e["policy"] for e in entries))
    scs = list(dict.fromkeys(e["scenario"] for e in entries))
    cell = {(e["scenario"], e["policy"]): e for e in entries}
    seeds = sorted({len(e.get("seeds") or ()) for e in entries})
    lines = [f"Fraction of the {' / '.join(map(str, seeds))} seeds that survive each scenario.",
             "", "| scenario | " + " | ".join(f"`{p}`" for p in pols) + " |",
             "| --- |" + " ---: |" * len(pols)]
    for sc in scs:
        row = [f"`{sc}`"] + ["-" if (sc, p) not in cell else
                             _f(cell[(sc, p)]["metrics"].get("survived"), ".2f") for p in pols]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


_FIGURES = (("survived", "survived", 1.0, ".2f"), ("zddot_rms", "zddot_rms [m/s²]", 1.0, ".3f"),
            ("gap_peak", "gap_peak [mm]", 1e3, ".2f"), ("u_peak", "u_peak [V]", 1.0, ".0f"))


def figures(data: Any) -> str:
    """One row per policy and scenario: episodes and the seed means of the main figures."""
    entries = _entries(data)
    lines = ["| policy | scenario | episodes | " + " | ".join(h for _, h, _, _ in _FIGURES)
             + " |", "| --- | --- | ---: |" + " ---: |" * len(_FIGURES)]
    for e in entries:
        m = e["metrics"]
        cells = [_f(None if m.get(k) is None else sc * m[k], fmt) for k, _, sc, fmt in _FIGURES]
        lines.append(f"| `{e['policy']}` | `{e['scenario']}` | {len(e.get('seeds') or ())} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)
