"""Sweeps on a real local Ray (``ray.init(num_cpus=2)`` through ``start_local_ray``): each
entry point bit for bit equal to serial, a worker killed mid-sweep, resume after an
interruption. Skipped where Ray is not installed (the ``[ray]`` extra; ``.ci/run`` has it)."""

from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

PRESET_AUTH = os.environ.get("RAY_AUTH_MODE")
os.environ.setdefault("RAY_AUTH_MODE", "token")  # before Ray is imported, as the CLIs do
ray = pytest.importorskip(
    "ray", reason='Ray is not installed: pip install -c constraints.txt -e ".[dev,ray]"')

from sweep_helpers import Interrupted, Item, completions, run_item  # noqa: E402

from maglev_gym.evaluation import leaderboard as lb  # noqa: E402
from maglev_gym.evaluation.chunks import EpisodeChunk, run_chunk  # noqa: E402
from maglev_gym.io import dumps_json  # noqa: E402
from maglev_gym.scenarios import fixed_split, get_scenario  # noqa: E402
from maglev_gym.sweeps import RayBackend, map_chunks, start_local_ray  # noqa: E402

ev = importlib.import_module("maglev_gym.evaluation.evaluate")  # the module, not the function

TESTS = str(Path(__file__).resolve().parent)
HANG_S = 1200
"""A client process's bound on a hang [s], far above its run time even on a busy machine: a
bound, not a timing the test depends on."""


@pytest.fixture(scope="session")
def local_ray():
    """One local Ray for the session, 2 CPUs, on 127.0.0.1; tests/ on the workers' path."""
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (TESTS, old) if p)
    try:
        yield start_local_ray(num_cpus=2)
    finally:
        ray.shutdown()
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old


def test_local_ray_listens_on_this_machine_only(local_ray):
    nodes = ray.nodes()
    assert len(nodes) == 1 and nodes[0]["NodeManagerAddress"] == "127.0.0.1"
    assert ray.cluster_resources()["CPU"] == 2
    if PRESET_AUTH is None:  # token authentication unless the user chose otherwise
        assert os.environ["RAY_AUTH_MODE"] == "token"
        assert (Path.home() / ".ray" / "auth_token").is_file() or os.environ.get("RAY_AUTH_TOKEN")
    if shutil.which("ss"):  # every listening socket of Ray's processes is on the loopback
        out = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout
        local = [ln.split()[3] for ln in out.splitlines() if len(ln.split()) > 3]
        gcs = ray.get_runtime_context().gcs_address
        for port in (nodes[0]["NodeManagerPort"], nodes[0]["ObjectManagerPort"],
                     int(gcs.rsplit(":", 1)[1])):
            mine = [a for a in local if a.rsplit(":", 1)[1] == str(port)]
            assert mine and all(a.startswith(("127.0.0.1:", "[::ffff:127.0.0.1]:"))
                                for a in mine), (port, mine)


EVAL = ["--policy", "paper", "--policy", "paper-ftc", "--scenario", "nominal-rough",
        "--scenario", "paper-gap-failure-gradient", "--seeds", "3", "--no-progress"]


def test_workers_run_at_the_drivers_priority(local_ray):
    """Ray's default worker niceness (15) would starve a sweep on a busy machine."""
    nice = ray.remote(lambda: os.nice(0))
    assert set(ray.get([nice.remote() for _ in range(4)])) == {os.nice(0)}


@pytest.fixture(scope="module")
def serial_json(tmp_path_factory):
    """The serial evaluate JSON of ``EVAL`` (the reference of the Ray runs)."""
    path = tmp_path_factory.mktemp("serial") / "serial.json"
    ev.main(EVAL + ["--json", str(path)])
    return path.read_bytes()


def test_evaluate_on_ray_equals_serial(local_ray, serial_json, tmp_path):
    ev.main(EVAL + ["--backend", "ray", "--chunk-size", "2", "--json", str(tmp_path / "ray.json")])
    assert (tmp_path / "ray.json").read_bytes() == serial_json  # bit for bit
    assert len(json.loads(serial_json)) == 4
    assert ray.is_initialized()  # the fixture's Ray is used, not shut down


def test_leaderboard_on_ray_equals_serial(local_ray, tmp_path):
    base = ["--policy", "paper-ftc", "--seeds", "1", "--episodes", "3", "--no-progress"]
    lb.main(base + ["--out", str(tmp_path / "s")])
    board = lb.main(base + ["--backend", "ray", "--chunk-size", "2", "--out", str(tmp_path / "r")])
    assert (tmp_path / "r" / "leaderboard.md").read_bytes() == \
        (tmp_path / "s" / "leaderboard.md").read_bytes()
    ser, ray_ = (json.loads((tmp_path / d / "leaderboard.json").read_text()) for d in "sr")
    assert ser["provenance"].pop("command") != ray_["provenance"].pop("command")
    assert ser == ray_  # everything but the command line that made it
    assert board["catalogue"][0]["episodes"] == len(board["catalogue_scenarios"])


def _chunks():
    scs = fixed_split("val", 6)
    return [EpisodeChunk("paper-ftc", tuple(scs[a:a + 2]), (a, a + 1), "vector",
                         episode_counts=True) for a in range(0, 6, 2)]


def test_worker_killed_mid_sweep_is_retried_and_counted_once(local_ray, tmp_path):
    """Chunk 1's first attempt kills its worker (os._exit); Ray re-runs it; the result equals
    serial and every chunk completed exactly once."""
    calls = str(tmp_path / "calls")
    items = [Item(i, c, calls, crash=(i == 1)) for i, c in enumerate(_chunks())]
    got = map_chunks(run_item, items, backend=RayBackend(max_retries=2), progress=False)
    assert (tmp_path / "crashed-1").exists()  # the worker did die once
    assert completions(calls) == {0: 1, 1: 1, 2: 1}
    ref = [run_chunk(c) for c in _chunks()]
    assert [dumps_json(r.rows) for r in got] == [dumps_json(r.rows) for r in ref]
    assert [r.counts.summary() for r in got] == [r.counts.summary() for r in ref]
    assert sum(len(r.rows) for r in got) == 6
    assert [row["seed"] for r in got for row in r.rows] == list(range(6))


def test_interrupted_ray_sweep_resumes_from_work_dir(local_ray, tmp_path):
    calls, wd = str(tmp_path / "calls"), tmp_path / "wd"
    n = 5
    sc = get_scenario("nominal-rough")
    payload = [EpisodeChunk("paper", (sc,), (i,), "vector") for i in range(n)]
    with pytest.raises(Interrupted):
        map_chunks(run_item, [Item(i, p, calls, fail=(i == n - 1), wait_for=n - 1,
                                   saved_in=str(wd)) for i, p in enumerate(payload)],
                   backend=RayBackend(), work_dir=wd, fingerprint="resume", progress=False)
    assert completions(calls) == {i: 1 for i in range(n - 1)}
    assert len(list(wd.glob("chunk-*.pkl"))) == n - 1  # every finished chunk was written
    got = map_chunks(run_item, [Item(i, p, calls) for i, p in enumerate(payload)],
                     backend=RayBackend(), work_dir=wd, fingerprint="resume", progress=False)
    assert completions(calls) == {i: 1 for i in range(n)}  # the rest ran, nothing twice
    assert [dumps_json(r.rows) for r in got] == [dumps_json(run_chunk(p).rows) for p in payload]


def test_address_connects_another_process_to_the_cluster(local_ray, serial_json, tmp_path):
    """``--address HOST:PORT`` of the (loopback-only) fixture cluster, from a separate client
    process: the tasks run there, the JSON equals serial, the cluster stays up."""
    import sys

    address = ray.get_runtime_context().gcs_address
    assert address.startswith("127.0.0.1:")
    out = subprocess.run([sys.executable, "-m", "maglev_gym.evaluate", *EVAL, "--backend", "ray",
                          "--address", address, "--chunk-size", "3",
                          "--json", str(tmp_path / "client.json")],
                         capture_output=True, text=True, timeout=HANG_S)
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "client.json").read_bytes() == serial_json
    assert ray.is_initialized() and ray.cluster_resources()["CPU"] == 2


def test_dataset_generation_on_ray_equals_serial(local_ray, tmp_path):
    """The classifier dataset's chunks on Ray: the same Parquet bytes as serial."""
    pytest.importorskip("pyarrow")
    from training.fdi.data import GenerateConfig, generate

    cfg = GenerateConfig({"train": 4, "val": 2, "test": 0}, chunk_size=2)
    serial = generate(tmp_path / "serial", cfg, progress=False)
    on_ray = generate(tmp_path / "ray", cfg, progress=False, backend=RayBackend())
    assert on_ray["files"] == serial["files"] and on_ray["content_hash"] == serial["content_hash"]


def test_rl_sweep_on_ray_equals_serial(local_ray, tmp_path):
    """A training-run sweep on Ray: the same per-trial figures as serial."""
    pytest.importorskip("stable_baselines3")
    from training.rl.sweep import sweep, trials_of

    fixed = {"algo": "ppo", "residual": "paper-ftc", "timesteps": "1024", "n_envs": "8",
             "n_steps": "128", "batch_size": "256", "eval_freq": "1024", "eval_episodes": "1",
             "checkpoint_freq": "1024"}
    res = {}
    for name, backend in (("serial", "serial"), ("ray", RayBackend())):
        out = tmp_path / name
        res[name] = sweep(out, trials_of(out, [0], {}, fixed), backend, progress=False)
    strip = [{k: v for k, v in t.items() if k != "out"} for t in res["serial"]["trials"]]
    assert strip == [{k: v for k, v in t.items() if k != "out"} for t in res["ray"]["trials"]]
    assert res["serial"]["by_point"] == res["ray"]["by_point"]
