"""RL seed / hyperparameter sweeps (``python -m training.rl sweep``): trials, resume, errors."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

from training.rl.sweep import SweepArgsError, main, trials_of  # noqa: E402

TINY = ["--set", "algo=ppo", "--set", "residual=paper-ftc", "--set", "timesteps=2048",
        "--set", "n_envs=8", "--set", "n_steps=128", "--set", "batch_size=256",
        "--set", "eval_freq=1024", "--set", "eval_episodes=1", "--set", "checkpoint_freq=1024",
        "--no-progress"]


def test_trials_grid_times_seeds_with_own_folders(tmp_path):
    t = trials_of(tmp_path, [0, 1], {"learning_rate": ["1e-4", "3e-4"]}, {"algo": "sac"})
    assert [(dict(x.point)["learning_rate"], x.seed) for x in t] == \
        [(1e-4, 0), (1e-4, 1), (3e-4, 0), (3e-4, 1)]
    assert len({x.out for x in t}) == 4 and all(dict(x.args)["algo"] == "sac" for x in t)
    assert t[0].out.endswith("learning_rate=0.0001/seed-0")
    with pytest.raises(SweepArgsError, match="unknown training argument"):
        trials_of(tmp_path, [0], {"lerning_rate": ["1"]}, {})
    with pytest.raises(SweepArgsError, match="set by the sweep"):
        trials_of(tmp_path, [0], {}, {"seed": "3"})
    with pytest.raises(SweepArgsError, match="not a int"):
        trials_of(tmp_path, [0], {}, {"n_envs": "many"})


def test_sweep_runs_skips_finished_trials_and_resumes(tmp_path):
    out = tmp_path / "sw"
    assert main(["--out", str(out), "--seeds", "0,1"] + TINY) == 0
    first = (out / "sweep.json").read_bytes()
    res = json.loads(first)
    assert [t["seed"] for t in res["trials"]] == [0, 1]
    assert all(t["summary"]["finished"] for t in res["trials"])
    assert res["by_point"][0]["point"] == "base"
    # a rerun skips the finished trials and writes the same file
    assert main(["--out", str(out), "--seeds", "0,1"] + TINY) == 0
    assert (out / "sweep.json").read_bytes() == first
    # an interrupted trial (no run.json yet, only the first checkpoint) is resumed from it
    trial = out / "base" / "seed-1"
    (trial / "run.json").unlink()
    for f in (trial / "checkpoints").glob("*_2048_steps*"):
        f.unlink()
    assert main(["--out", str(out), "--seeds", "0,1"] + TINY) == 0
    again = json.loads((out / "sweep.json").read_bytes())
    assert again["trials"][1]["summary"]["timesteps"] == 2048
    part = json.loads((trial / "run.json").read_text())["parts"]
    assert part[-1]["start_timesteps"] == 1024  # continued, not restarted
    assert again["trials"][0] == res["trials"][0]  # the finished trial untouched

def test_sweep_cli_errors_are_typed(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--seeds", "a,b"])
    assert "--seeds" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--grid", "gamma"])
    assert "KEY=VALUE" in capsys.readouterr().err
