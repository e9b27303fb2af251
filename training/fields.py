"""The docstring of each field of a cleanrl-style ``Args`` dataclass, for ``--help``."""

from __future__ import annotations

import ast
import inspect

__all__ = ["field_docs"]


def field_docs(cls: type) -> dict[str, str]:
    """Each annotated field's docstring: the string statement after it in ``cls``'s body."""
    body = ast.parse(inspect.getsource(cls)).body[0].body
    docs = {}
    for a, b in zip(body, body[1:], strict=False):
        if (isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr)
                and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str)):
            docs[a.target.id] = b.value.value
    return docs
