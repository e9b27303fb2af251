"""Markdown formatting shared by the report's sections: numbers, tables, units."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

UNITS = {"zddot_rms": "m/s^2", "i_rms": "A", "gap_rms": "mm", "gap_peak": "mm",
          "u_peak": "V", "settling_time": "s", "u_noise_rms": "V", "pm": "deg",
          "inner_crossover_hz": "Hz", "outer_crossover_hz": "Hz"}
SCALE = {"gap_rms": 1e3, "gap_peak": 1e3}


def fmt_num(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    x = float(x)
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf"
    if x == 0:
        return "0"
    return f"{x:.{digits}g}" if abs(x) < 10 ** digits else f"{x:.0f}"


def fmt_pm(mean: float, se: float, digits: int = 3) -> str:
    if not math.isfinite(se):
        return fmt_num(mean, digits)
    return f"{fmt_num(mean, digits)} ± {fmt_num(se, 2)}"


def fmt_pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:+.1f} %"


def md_table(head: Sequence[str], rows: Sequence[Sequence[str]], align: str = "") -> str:
    align = align or "l" + "r" * (len(head) - 1)
    sep = ["---:" if a == "r" else ":---:" if a == "c" else "---" for a in align]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join(sep) + " |"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def limit_text(limit: Any, scale: float = 1.0) -> str:
    if isinstance(limit, tuple):
        return f"{fmt_num(limit[0] * scale)} - {fmt_num(limit[1] * scale)}"
    return f"< {fmt_num(limit * scale)}"
