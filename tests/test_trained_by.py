"""Every registered policy says what produced its parameters (``trained_by``), and a shipped
model is named after it."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from maglev_gym.evaluation.interfaces import NOT_STATED, trained_by
from maglev_gym.evaluation.registry import make_policy


def test_trained_by_reads_only_the_attribute():
    class Bare:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return observation[..., :1], state

    assert trained_by(Bare()) == NOT_STATED
    b = Bare()
    b.trained_by = "  "
    assert trained_by(b) == NOT_STATED
    b.trained_by = "grid search"
    assert trained_by(b) == "grid search"


def test_every_registered_policy_states_what_trained_it():
    # a fresh interpreter: only the installed plug-ins' names (other tests register their own)
    code = ("from maglev_gym.evaluation.interfaces import NOT_STATED, trained_by\n"
            "from maglev_gym.evaluation.registry import make_policy, registered_policies\n"
            "names = registered_policies()\n"
            "print(len(names))\n"
            "print([n for n in names if trained_by(make_policy(n)) == NOT_STATED])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split("\n")
    assert int(out[0]) >= 5 and out[1] == "[]", out


def test_baselines_trained_by_follow_their_design_files(tmp_path):
    from baselines.gains import FDI_TRAINED_BY, PAPER_TRAINED_BY
    from baselines.integral import PAPER_I_PATH

    data = json.loads(PAPER_I_PATH.read_text())
    assert trained_by(make_policy("paper-i")) == data["trained_by"]
    assert trained_by(make_policy("paper-i-ftc")) == f"{data['trained_by']}; {FDI_TRAINED_BY}"
    assert trained_by(make_policy("paper")) == PAPER_TRAINED_BY
    f = tmp_path / "mine.json"
    gains = json.loads((PAPER_I_PATH.parent / "paper_controller.json").read_text())["gains"]
    f.write_text(json.dumps({"gains": gains}))
    assert trained_by(make_policy(str(f))) == NOT_STATED  # a file that does not say
    f.write_text(json.dumps({"gains": gains, "trained_by": "hand tuning"}))
    assert trained_by(make_policy(str(f))) == "hand tuning"
    assert trained_by(make_policy(f"ftc:{f}")) == f"hand tuning; {FDI_TRAINED_BY}"


def test_the_behaviour_clone_ships_once_named_after_it():
    pytest.importorskip("stable_baselines3")
    from training.rl.registration import MODELS_DIR, shipped_models

    names = set(shipped_models())
    assert "bc-paper" in names and not names & {"ppo", "sac"}
    card = json.loads((MODELS_DIR / "bc-paper" / "card.json").read_text())
    assert card["name"] == "bc-paper" and card["best_at_timesteps"] <= 64
    assert card["trained_by"].startswith("behaviour cloning of paper")
    assert trained_by(make_policy("bc-paper")) == card["trained_by"]
    for name in names - {"bc-paper"}:  # the others kept an RL-trained network
        c = json.loads((MODELS_DIR / name / "card.json").read_text())
        assert c["best_at_timesteps"] > 64, name
        assert trained_by(make_policy(name)) == c["trained_by"]
        assert c["trained_by"].startswith(c["algo"].upper()), name


def test_ship_names_what_produced_the_weights():
    pytest.importorskip("stable_baselines3")
    from training.rl.ship import trained_by as ship_trained_by

    cfg = {"args": {"n_envs": 64, "bc_baseline": "paper"}, "pipeline": {"residual": None}}
    assert ship_trained_by({"algo": "sac", "timesteps": 64}, cfg) == \
        "behaviour cloning of paper (no SAC update kept)"
    assert ship_trained_by({"algo": "ppo", "timesteps": 128_000}, cfg) == \
        "PPO, 128,000 env steps, from a behaviour clone of paper"
    cfg = {"args": {"n_envs": 8, "bc_baseline": "none"}, "pipeline": {"residual": "paper-ftc"}}
    assert ship_trained_by({"algo": "ppo", "timesteps": 800}, cfg) == \
        "PPO, 800 env steps (residual on paper-ftc)"
