"""maglev_gym.io: the one atomic writer and the one JSON encoder."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from maglev_gym.io import atomic_path, atomic_write_text, to_jsonable, write_json


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    p = tmp_path / "sub" / "a.txt"
    atomic_write_text(p, "one")
    atomic_write_text(p, "two")
    assert p.read_text() == "two"
    assert sorted(x.name for x in p.parent.iterdir()) == ["a.txt"]


def test_failed_write_keeps_old_file_and_removes_temp(tmp_path):
    p = tmp_path / "a.json"
    write_json({"x": 1}, p)
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(p) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert json.loads(p.read_text()) == {"x": 1}
    assert [x.name for x in tmp_path.iterdir()] == ["a.json"]
    with pytest.raises(TypeError, match="object"):  # unencodable: old file kept too
        write_json({"x": object()}, p)
    assert json.loads(p.read_text()) == {"x": 1}
    assert [x.name for x in tmp_path.iterdir()] == ["a.json"]


def test_encoder_arrays_scalars_nonfinite_paths_dataclasses(tmp_path):
    @dataclass
    class D:
        a: float
        b: tuple

    data = {"arr": np.array([[1.0, np.nan], [np.inf, -2.5]]), "i": np.int64(3),
            "f": np.float32(0.5), "b": np.bool_(True), "inf": math.inf, "p": Path("x/y"),
            "d": D(1.0, (2, np.float64(-np.inf))), 7: {1, 2}}
    out = to_jsonable(data)
    assert out == {"arr": [[1.0, None], [None, -2.5]], "i": 3, "f": 0.5, "b": True,
                   "inf": None, "p": "x/y", "d": {"a": 1.0, "b": [2, None]}, "7": [1, 2]}
    path = write_json(data, tmp_path / "r.json")
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text)["arr"] == [[1.0, None], [None, -2.5]]


def test_read_json_object_typed_errors(tmp_path):
    from maglev_gym.io import read_json_object

    class MyError(ValueError):
        pass

    good = tmp_path / "g.json"
    write_json({"gains": {"a": 1}}, good)
    assert read_json_object(good, "thing", MyError, key="gains") == {"a": 1}
    z = tmp_path / "m.zip"
    z.write_bytes(b"PK\x03\x04\xaa\xff\xfe")
    cases = [(z, "cannot read thing"), (tmp_path / "none.json", "cannot read thing"),
             (tmp_path / "bad.json", "not valid JSON"), (tmp_path / "list.json", "an object"),
             (tmp_path / "nokey.json", "with 'gains'")]
    (tmp_path / "bad.json").write_text("{nope")
    (tmp_path / "list.json").write_text("[1, 2]")
    (tmp_path / "nokey.json").write_text("{}")
    for path, what in cases:
        with pytest.raises(MyError, match=what):
            read_json_object(path, "thing", MyError, key="gains")
