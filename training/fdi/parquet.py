"""Reading the classifier dataset's Parquet parts (written by :mod:`training.fdi.data`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from training.fdi.episodes import DataError

__all__ = ["load_split"]


def load_split(root: str | Path, split: str, columns: Sequence[str] | None = None
               ) -> tuple[Any, Any]:
    """The steps and episodes tables of one split (``pyarrow.Table``), episodes in order.

    Parts whose columns differ in nullability alone read together (the columns are
    nullable then): :func:`~training.fdi.data.write_parquet` declares the steps table's
    columns non-nullable, other writers need not.

    Raises:
        DataError: no such split in ``root``.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = Path(root) / split
    steps = sorted(d.glob("steps-*.parquet"))
    eps = sorted(d.glob("episodes-*.parquet"))
    if not steps or len(steps) != len(eps):
        raise DataError(f"no complete split {split!r} under {root} (run `python -m training.fdi "
                        "generate` first)")
    st = pa.concat_tables([pq.read_table(p, columns=list(columns) if columns else None)
                           for p in steps], promote_options="default")
    ep = pa.concat_tables([pq.read_table(p) for p in eps], promote_options="default")
    return st, ep
