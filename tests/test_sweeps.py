"""Sweeps without Ray: chunk order, resume from a work dir, chunking never changes a result,
typed errors (maglev_gym.sweeps, maglev_gym.evaluation.chunks). Ray: test_sweeps_ray.py."""

from __future__ import annotations

import importlib
import importlib.util
import json
import pickle
import sys

import pytest
from sweep_helpers import Interrupted, Item, completions, run_item

from maglev_gym.evaluation import chunks as ch
from maglev_gym.evaluation import make_policy
from maglev_gym.evaluation.classification import ClassificationCounts
from maglev_gym.io import dumps_json
from maglev_gym.scenarios import get_scenario
from maglev_gym.sweeps import (
    SerialBackend,
    SweepError,
    WorkDir,
    fingerprint_of,
    make_backend,
    map_chunks,
)

ev = importlib.import_module("maglev_gym.evaluation.evaluate")  # the module, not the function

SCEN = ["--scenario", "nominal-rough", "--scenario", "paper-gap-failure-gradient"]


def _items(tmp_path, n=6, fail_at=None):
    return [Item(i, i + 1, str(tmp_path / "calls"), fail=(i == fail_at)) for i in range(n)]


# ------------------------------------------------------------------ map_chunks
def test_map_chunks_is_in_chunk_order_once_each(tmp_path):
    items = _items(tmp_path)
    assert map_chunks(run_item, items, progress=False) == [(i + 1) ** 2 for i in range(6)]
    assert completions(tmp_path / "calls") == {i: 1 for i in range(6)}
    assert map_chunks(run_item, [], progress=False) == []


def test_interrupted_sweep_resumes_from_the_work_dir(tmp_path):
    """Chunks 0-2 finish, 3 is interrupted: their files are there; the rerun runs 3-5 only."""
    wd = tmp_path / "wd"
    with pytest.raises(Interrupted):
        map_chunks(run_item, _items(tmp_path, fail_at=3), work_dir=wd, progress=False,
                   fingerprint="sweep-a")
    assert sorted(p.name for p in wd.glob("chunk-*")) == [f"chunk-00000{i}.pkl" for i in range(3)]
    assert not list(wd.glob(".*tmp*"))  # no torn temporary file left
    out = map_chunks(run_item, _items(tmp_path), work_dir=wd, progress=False,
                     fingerprint="sweep-a")
    assert out == [(i + 1) ** 2 for i in range(6)]
    assert completions(tmp_path / "calls") == {i: 1 for i in range(6)}  # nothing twice
    # a third run loads everything and runs nothing
    assert map_chunks(run_item, _items(tmp_path), work_dir=wd, progress=False,
                      fingerprint="sweep-a") == out
    assert completions(tmp_path / "calls") == {i: 1 for i in range(6)}
    # another sweep is refused, never mixed in
    with pytest.raises(SweepError, match="another sweep"):
        map_chunks(run_item, _items(tmp_path, n=5), work_dir=wd, progress=False)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(SweepError, match="is a file"):
        WorkDir(tmp_path / "afile", "f", 1)


def test_fingerprint_depends_on_function_and_chunks(tmp_path):
    a = _items(tmp_path)
    assert fingerprint_of(run_item, a) == fingerprint_of(run_item, _items(tmp_path))
    assert fingerprint_of(run_item, a) != fingerprint_of(run_item, a[:-1])
    assert fingerprint_of(run_item, a) != fingerprint_of(completions, a)


def test_backend_errors_are_typed_and_named(monkeypatch):
    with pytest.raises(SweepError, match=r"'foo'.*\['serial', 'ray'\]"):
        make_backend("foo")
    with pytest.raises(SweepError, match="needs backend 'ray'"):
        make_backend("serial", address="auto")
    assert isinstance(make_backend("serial"), SerialBackend)
    with pytest.raises(SweepError, match="neither a name nor a backend"):
        map_chunks(run_item, [], backend=3)
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "ray" else real(name, *a))
    with pytest.raises(SweepError, match=r'pip install .*-e "\.\[ray\]"'):
        make_backend("ray")


@pytest.mark.parametrize("argv, message", [
    (["--backend", "foo"], "invalid choice: 'foo'"),
    (["--chunk-size", "0"], "--chunk-size 0: must be an integer >= 1"),
    (["--address", "auto"], "--address auto: needs --backend ray"),
])
def test_cli_rejects_bad_sweep_options(argv, message, capsys):
    with pytest.raises(SystemExit):
        ev.main(["--policy", "paper", "--scenario", "nominal-rough", "--seeds", "1"] + argv)
    assert message in capsys.readouterr().err


def test_cli_without_ray_says_how_to_install(monkeypatch, capsys):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "ray" else real(name, *a))
    with pytest.raises(SystemExit):
        ev.main(["--policy", "paper", "--scenario", "nominal-rough", "--backend", "ray"])
    assert 'pip install -c constraints.txt -e ".[ray]"' in capsys.readouterr().err


def test_progress_without_tqdm_prints_lines(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm -> ImportError
    map_chunks(run_item, _items(tmp_path, n=3), desc="test chunks")
    err = capsys.readouterr().err
    assert "test chunks: 0/3 chunks" in err and "test chunks: 3/3 chunks" in err


# ---------------------------------------------------------- evaluation chunks
def test_counts_pickle_round_trip():
    from maglev_gym.evaluation.rollout import rollout

    c = ClassificationCounts(("gap", "flux", "current", "accel"))
    c.add_record(rollout(make_policy("paper-ftc"), "paper-gap-failure-gradient", 0))
    back = pickle.loads(pickle.dumps(c))
    assert back.summary() == c.summary() and back.summary()["overall"]["faulty_steps"] > 0
    back.merge(c)  # still a working accumulator
    assert back.summary()["overall"]["faulty_steps"] == 2 * c.summary()["overall"]["faulty_steps"]


def _json(tmp_path, name, argv):
    out = tmp_path / name
    ev.main(["--policy", "paper-ftc", *SCEN, "--seeds", "3",
             "--json", str(out), "--no-progress", *argv])
    return out.read_bytes()


def test_chunk_size_and_mode_never_change_the_json(tmp_path):
    """Bit for bit: one env per episode, vector in chunks of 1, 2 and 32; stream in chunks."""
    single = _json(tmp_path, "a.json", [])
    assert _json(tmp_path, "b.json", ["--vector", "--chunk-size", "1"]) == single
    assert _json(tmp_path, "c.json", ["--vector", "--chunk-size", "2"]) == single
    assert (_json(tmp_path, "e.json", ["--stream", "--chunk-size", "2"])
            == _json(tmp_path, "f.json", ["--stream", "--chunk-size", "3"]))
    data = json.loads(single)
    assert [d["seeds"] for d in data] == [[0, 1, 2]] * 2
    # the library call (one unchunked run) gives the same entry
    pol = make_policy("paper-ftc")
    ref, _ = ev.evaluate(pol, get_scenario("paper-gap-failure-gradient"), [0, 1, 2],
                         label="paper-ftc", spec="paper-ftc", vector=True)
    assert dumps_json(ref) == dumps_json(data[1])


def test_cli_resumes_from_work_dir(tmp_path, monkeypatch):
    wd = tmp_path / "wd"
    first = _json(tmp_path, "a.json", ["--vector", "--chunk-size", "2", "--work-dir", str(wd)])
    files = sorted(wd.glob("chunk-*.pkl"))
    assert len(files) == 4  # 2 scenarios x ceil(3 / 2)
    files[2].unlink()  # as if the sweep had been killed before chunk 5 was written
    calls = []
    real = ch.run_chunk

    def counting(chunk):
        calls.append(chunk)
        return real(chunk)

    counting.__qualname__, counting.__module__ = real.__qualname__, real.__module__
    monkeypatch.setattr(ch, "run_chunk", counting)
    again = _json(tmp_path, "b.json", ["--vector", "--chunk-size", "2", "--work-dir", str(wd)])
    assert again == first and len(calls) == 1  # only the missing chunk ran
    with pytest.raises(SystemExit):  # other seeds: another sweep, refused
        ev.main(["--policy", "paper-ftc", *SCEN, "--seeds", "2", "--vector", "--chunk-size", "2",
                 "--work-dir", str(wd), "--no-progress"])


def test_run_jobs_errors():
    sc = get_scenario("nominal-rough")
    with pytest.raises(ValueError, match="chunk_size = 0"):
        ch.run_jobs([ch.Job("paper", (sc,), (0,))], chunk_size=0)
    with pytest.raises(ValueError, match="mode 'fast'"):
        ch.run_jobs([ch.Job("paper", (sc,), (0,))], mode="fast")
    with pytest.raises(ValueError, match="2 seeds and 1 scenarios"):
        ch.run_jobs([ch.Job("paper", (sc,), (0, 1))])


def test_core_and_clis_do_not_import_ray():
    """Ray is imported only when the ray backend runs: the core works without it."""
    import subprocess

    code = ("import sys\n"
            "import maglev_gym.evaluation.evaluate, maglev_gym.evaluation.leaderboard\n"
            "import maglev_gym.sweeps, maglev_gym.sweeps.cli\n"
            "maglev_gym.sweeps.make_backend('serial')\n"
            "import importlib.util\n"
            "if importlib.util.find_spec('ray'):\n"
            "    maglev_gym.sweeps.make_backend('ray')  # connects only when it runs\n"
            "assert 'ray' not in sys.modules, 'ray imported'\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
