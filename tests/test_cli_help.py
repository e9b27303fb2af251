"""Every command line answers --help with exit status 0, its subcommands one line each,
and its defaults; the first run warns that the kernels compile."""

from __future__ import annotations

import importlib

import pytest

from maglev_gym import numba_cache
from maglev_gym.subcommands import dispatch


def _help(capsys, main, argv=("--help",)):
    with pytest.raises(SystemExit) as exc:
        main(list(argv))
    assert exc.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("module", ["maglev_gym.evaluation.evaluate",
                                    "maglev_gym.evaluation.leaderboard",
                                    "maglev_gym.evaluation.results",
                                    "training.fdi.minari_export",
                                    "baselines.calibrate_fdi",
                                    "maglev_gym.docs_tables",
                                    "baselines.analysis.designs"])
def test_help_exits_0_and_shows_defaults(module, capsys):
    out = _help(capsys, importlib.import_module(module).main)
    assert out.startswith("usage: python -m ") and "default" in out


def test_training_fdi_lists_its_subcommands(capsys):
    from training.fdi.__main__ import COMMANDS, main

    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    names = ("generate", "train", "tune-loop", "tune-noise", "evaluate", "tune-cusum", "ship",
             "minari")
    for name in names:
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(name + " "))
        assert len(line.split(None, 1)[1]) > 10  # a one-line summary
    assert set(COMMANDS) == set(names)
    assert main([]) == 2 and main(["nope"]) == 2
    assert "unknown subcommand 'nope'" in capsys.readouterr().err


def test_training_rl_lists_its_subcommands(capsys):
    rl = importlib.import_module("training.rl.__main__")
    assert dispatch("python -m training.rl", "RL", rl.COMMANDS, ["-h"]) == 0
    out = capsys.readouterr().out
    for name in ("train", "ship", "goals", "figures", "sweep"):
        assert any(ln.strip().startswith(name + " ") for ln in out.splitlines())
    with pytest.raises(SystemExit) as exc:
        rl.COMMANDS["train"][1](["--help"])
    assert exc.value.code == 0 and "default" in capsys.readouterr().out


def test_compile_notice_only_before_the_kernels_are_cached(monkeypatch):
    import maglev_gym.functional  # noqa: F401  (its kernels are cached on import and use)

    if numba_cache.kernels_cached():
        assert numba_cache.compile_notice() is None
    monkeypatch.setattr(numba_cache, "_MARKERS", ("no-such-kernel-*.nbi",))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert not numba_cache.kernels_cached()
    assert "compiling the numba kernels" in numba_cache.compile_notice()
