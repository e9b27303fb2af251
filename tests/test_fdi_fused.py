"""The fused data loop (training.fdi.fused) against the reference loop (run_vector), bit for bit."""

from __future__ import annotations

import hashlib
import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pyarrow")

import training.fdi.data as data  # noqa: E402
from training.fdi import fused  # noqa: E402
from training.fdi.data import DataError, GenerateConfig, fly_chunk, generate  # noqa: E402
from training.fdi.episodes import EpisodeConfig, episode_spec  # noqa: E402


def _specs(a: int, b: int, durations: dict[int, float] | None = None):
    """Train episodes ``a .. b-1``, some with another duration (a shorter time limit)."""
    out = []
    for i in range(a, b):
        s = episode_spec("train", i, EpisodeConfig())
        if durations and i in durations:
            s = replace(s, scenario=replace(s.scenario, duration=durations[i]))
        out.append(s)
    return out


def _assert_same_tables(ref, new):
    (rs, re_), (ns, ne) = ref, new
    assert rs.schema == ns.schema and rs.num_rows == ns.num_rows
    for name in rs.column_names:
        a, b = rs.column(name).to_numpy(), ns.column(name).to_numpy()
        if a.dtype.kind == "f":  # bit for bit, NaN payloads included
            a, b = a.view(np.uint32), b.view(np.uint32)
        assert np.array_equal(a, b), name
    assert re_.schema == ne.schema
    for x, y in zip(re_.to_pylist(), ne.to_pylist(), strict=True):
        assert x.keys() == y.keys()
        for k in x:
            same = (x[k] == y[k] or (isinstance(x[k], float) and math.isnan(x[k])
                                     and math.isnan(y[k])))
            assert same, (k, x[k], y[k])


@pytest.fixture(scope="module")
def mixed():
    """Episodes 16-41: healthy ones, every fault type, double faults, five lost episodes
    (terminated between samples 1554 and 2134) and three shorter time limits, flown by
    the reference loop."""
    specs = _specs(16, 42, {17: 1.2, 25: 2.0, 30: 0.5})
    return specs, fly_chunk(specs, loop="reference")


def test_fused_loop_equals_the_reference_loop_bit_for_bit(mixed, monkeypatch):
    specs, ref = mixed
    steps_t, eps_t = ref
    lengths = eps_t.column("steps").to_pylist()
    lost = eps_t.column("lost").to_pylist()
    # the mix the equality is shown on
    assert sum(lost) >= 4 and len(set(lengths)) >= 6
    assert {1201, 2001, 501} <= set(lengths)
    assert any(n == 2 for n in eps_t.column("n_faults").to_pylist())
    assert len(set(eps_t.column("fault_type").to_pylist()) - {""}) >= 7

    def no_run_vector(*a, **k):
        raise AssertionError("the fused loop fell back to run_vector")

    monkeypatch.setattr(data, "run_vector", no_run_vector)
    for block in (5, fused.BLOCK, 1):  # blocks with a remainder, the default, one episode
        monkeypatch.setattr(fused, "BLOCK", block)
        _assert_same_tables(ref, fly_chunk(specs))


def test_fused_buffers_are_reused_in_turn_and_tables_stay_valid(mixed):
    specs, ref = mixed
    buf = data.ColumnBuffers()
    first = fly_chunk(specs, buffers=buf)
    second = fly_chunk(specs[:7], buffers=buf)  # the other set: the first table intact
    _assert_same_tables(ref, first)
    _assert_same_tables(fly_chunk(specs[:7], loop="reference"), second)
    third = fly_chunk(specs, buffers=buf)  # the first set again, overwritten
    _assert_same_tables(ref, third)


def test_a_chunk_started_beforehand_flies_the_same_tables(mixed):
    specs, ref = mixed
    started = data.start_chunk(specs)
    _assert_same_tables(ref, fly_chunk(specs, started=started))
    assert started[0].closed  # closed by fly_chunk
    assert data.start_chunk(specs, loop="reference") is None
    other = data.start_chunk(specs[:3])
    with pytest.raises(DataError, match="started env of 3 episodes for 26 seeds"):
        fly_chunk(specs, started=other)
    assert other[0].closed
    with pytest.raises(DataError, match="consecutive"):
        data.start_chunk([specs[1], specs[0]])


def test_parquet_parts_read_back_bit_for_bit_with_nullable_ones(mixed, tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from training.fdi.parquet import load_split

    _, (steps_t, eps_t) = mixed
    assert not any(f.nullable for f in steps_t.schema)
    (tmp_path / "train").mkdir()
    digest = data.write_parquet(steps_t, tmp_path / "train" / "steps-00000.parquet")
    assert digest == hashlib.sha256((tmp_path / "train" / "steps-00000.parquet").read_bytes()
                                    ).hexdigest()
    data.write_parquet(eps_t, tmp_path / "train" / "episodes-00000.parquet")
    back = load_split(tmp_path, "train")
    _assert_same_tables((steps_t, eps_t), back)
    # a part written with pyarrow's defaults (nullable columns) beside it
    nullable = pa.schema([f.with_nullable(True) for f in steps_t.schema])
    pq.write_table(steps_t.cast(nullable), tmp_path / "train" / "steps-00001.parquet")
    pq.write_table(eps_t, tmp_path / "train" / "episodes-00001.parquet")
    st, ep = load_split(tmp_path, "train")
    assert st.num_rows == 2 * steps_t.num_rows and ep.num_rows == 2 * eps_t.num_rows
    for name in steps_t.column_names:
        a = steps_t.column(name).to_numpy()
        b = st.column(name).to_numpy()
        if a.dtype.kind == "f":
            a, b = a.view(np.uint32), b.view(np.uint32)
        assert np.array_equal(np.concatenate([a, a]), b), name


def test_generate_writes_the_reference_loops_tables(tmp_path):
    cfg = GenerateConfig({"train": 5, "val": 2}, chunk_size=2)
    m = generate(tmp_path / "d", cfg, progress=False)
    for split, n in cfg.episodes.items():
        for a in range(0, n, cfg.chunk_size):
            specs = [episode_spec(split, i, cfg.episode) for i in range(a, min(n, a + 2))]
            for name, table in zip(("steps", "episodes"), fly_chunk(specs, loop="reference"),
                                   strict=True):
                path = tmp_path / f"{split}-{name}-{a}.parquet"
                data.write_parquet(table, path)
                rel = f"{split}/{name}-{a // cfg.chunk_size:05d}.parquet"
                assert m["files"][rel] == hashlib.sha256(path.read_bytes()).hexdigest(), rel


def test_a_python_fault_type_takes_the_reference_loop(user_fault_type, monkeypatch):
    specs = _specs(0, 3, {0: 0.4, 1: 0.4, 2: 0.4})
    user = {"type": user_fault_type, "sensor": "current", "magnitude": 2.0, "onset": 0.1}
    specs[1] = replace(specs[1], scenario=replace(specs[1].scenario, faults=(user,)))
    ref = fly_chunk(specs, loop="reference")
    assert ref[0].column("fault_active_current").to_numpy().any()
    calls = []
    run_vector = data.run_vector
    monkeypatch.setattr(data, "run_vector", lambda *a, **k: calls.append(1) or run_vector(*a, **k))
    _assert_same_tables(ref, fly_chunk(specs))
    assert calls == [1]


def test_fly_chunk_rejects_bad_input():
    specs = _specs(0, 2)
    with pytest.raises(DataError, match=r"loop = 'compiled' unknown; allowed: \('fused'"):
        fly_chunk(specs, loop="compiled")
    with pytest.raises(DataError, match="at least one episode"):
        fly_chunk([])
    with pytest.raises(DataError, match="consecutive"):
        fly_chunk([specs[1], specs[0]])


def test_fly_oracle_rejects_bad_blocks_buffers_and_strides():
    from baselines.fdi import paper_ftc

    specs = _specs(0, 2, {0: 0.1, 1: 0.1})
    ctrl = paper_ftc(external_isolation=True)
    args = (ctrl, [s.scenario for s in specs], [s.env_seed for s in specs], np.zeros(2), 1e-3)
    buf = data.ColumnBuffers.alloc(2 * 101)
    with pytest.raises(DataError, match="block = 0 must be an integer >= 1"):
        fused.fly_oracle(*args, *buf, 101, 0)
    with pytest.raises(DataError, match=r"floats buffer must be a float32 array of shape"):
        fused.fly_oracle(*args, buf[0].astype(np.float64), *buf[1:], 101)
    with pytest.raises(DataError, match=r"label buffer .* \(3, >= 202\)"):
        fused.fly_oracle(*args, *buf[:2], buf[2][:, :150], 101)
    with pytest.raises(DataError, match="episodes of up to 101 samples .* stride = 100"):
        fused.fly_oracle(*args, *buf, 100)
    lengths, lost = fused.fly_oracle(*args, *buf, 101)
    assert lengths.tolist() == [101, 101] and not lost.any()


def test_a_detector_flyer_takes_the_reference_loop(monkeypatch):
    pytest.importorskip("torch")
    from training.fdi.inference import SHIPPED

    specs = _specs(19, 21, {19: 0.3, 20: 0.3})
    specs = [replace(s, scenario=replace(s.scenario, faults=(
        {"type": "bias", "sensor": "gap", "magnitude": 0.004, "onset": 0.1},))) for s in specs]
    ref = fly_chunk(specs, flyer=str(SHIPPED), loop="reference")
    calls = []
    run_vector = data.run_vector
    monkeypatch.setattr(data, "run_vector", lambda *a, **k: calls.append(1) or run_vector(*a, **k))
    _assert_same_tables(ref, fly_chunk(specs, flyer=str(SHIPPED)))
    assert calls == [1] and ref[0].num_rows == 2 * 301
    assert ref[0].column("fault_active_gap").to_numpy().sum() == 2 * 201
