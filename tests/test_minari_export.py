"""The Minari export of the labelled FDI episodes reads back as the Parquet data it came from."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

minari = pytest.importorskip("minari", reason="minari is not installed (pip install -c "
                                              "constraints.txt -e '.[minari]')")

from maglev_gym.evaluation.registry import registered_policies  # noqa: E402
from maglev_gym.params import EMSParams  # noqa: E402
from training.fdi.data import GenerateConfig, generate  # noqa: E402
from training.fdi.episodes import DataError, EpisodeConfig  # noqa: E402
from training.fdi.minari_export import MAX_POLICY, export_minari  # noqa: E402
from training.fdi.parquet import load_split  # noqa: E402

SENSORS = ("gap", "flux", "current")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("minari")
    mp = pytest.MonkeyPatch()
    mp.setenv("MINARI_DATASETS_PATH", str(root / "datasets"))
    cfg = GenerateConfig({"train": 4}, chunk_size=4,
                         episode=EpisodeConfig(duration={"train": 1.0, "val": 1.0, "test": 1.0}))
    manifest = generate(root / "data", cfg, progress=False)
    export_minari(root / "data", "train", "maglev/fdi-tiny-train-v0", ref_episodes=2)
    yield root, manifest, minari.load_dataset("maglev/fdi-tiny-train-v0")
    mp.undo()


def test_minari_dataset_holds_the_parquet_episodes(exported):
    root, _, ds = exported
    steps, eps = load_split(root / "data", "train")
    cols = {c: steps.column(c).to_numpy(zero_copy_only=False) for c in steps.column_names}
    assert ds.total_episodes == eps.num_rows == 4
    assert (root / "datasets" / "maglev" / "fdi-tiny-train-v0").is_dir()  # MINARI_DATASETS_PATH
    u_o, G_o = EMSParams().u_o, EMSParams().G_o
    for ep, row in zip(ds.iterate_episodes(), eps.to_pylist(), strict=True):
        sel = cols["episode"] == row["episode"]
        n = int(sel.sum())
        assert ep.observations.shape == (n, 3) and ep.actions.shape == (n - 1, 1)
        for j, s in enumerate(SENSORS):
            np.testing.assert_array_equal(ep.observations[:, j],
                                          cols[f"{s}_reading"][sel].astype(np.float64))
            np.testing.assert_array_equal(ep.infos[f"fault_label_{s}"],
                                          cols[f"fault_label_{s}"][sel])
            np.testing.assert_array_equal(ep.infos[f"fault_active_{s}"],
                                          cols[f"fault_active_{s}"][sel])
        # the action is the command the next sample records as u_prev
        np.testing.assert_allclose(u_o + 300.0 * ep.actions[:, 0], cols["u_prev"][sel][1:],
                                   rtol=1e-5)
        # the env's reward is at most its gap term, from the true gap (other terms >= 0)
        dg = (ep.infos["true_gap"][1:] - G_o) / 5e-3
        assert np.all(ep.rewards > 0) and np.all(ep.rewards <= np.exp(-dg ** 2) + 1e-5)
        assert ep.terminations[-1] == row["lost"] and ep.truncations[-1] != row["lost"]
        assert not ep.terminations[:-1].any() and not ep.truncations[:-1].any()
    assert any(ep.infos["fault_label_gap"].any() or ep.infos["fault_label_flux"].any()
               or ep.infos["fault_label_current"].any() for ep in ds.iterate_episodes())


def test_minari_metadata_names_the_source(exported):
    _, manifest, ds = exported
    md = ds.storage.metadata
    assert ds.spec.env_spec.id == "MaglevEMS-v0"
    assert md["parquet_manifest_content_hash"] == manifest["content_hash"]
    assert manifest["content_hash"] in md["description"]
    assert "oracle" in md["algorithm_name"] and md["flying_policy"] == "oracle"
    refs = md["reference_returns"]
    assert refs["paper"] is not None and 0 < refs["paper"] <= 1001
    if MAX_POLICY in registered_policies():
        assert md["ref_min_score"] == pytest.approx(refs["paper"])
        assert md["ref_max_score"] == pytest.approx(refs[MAX_POLICY])
    else:
        assert "ref_max_score" not in md and refs[MAX_POLICY] is None
        assert "not registered" in md["description"]
    assert math.isfinite(refs["paper"])


def test_minari_export_refuses_bad_input(exported, tmp_path):
    root, _, _ = exported
    with pytest.raises(DataError, match="exists already"):
        export_minari(root / "data", "train", "maglev/fdi-tiny-train-v0", ref_episodes=0)
    with pytest.raises(DataError, match="needs a version"):
        export_minari(root / "data", "train", "maglev/fdi-tiny", ref_episodes=0)
    with pytest.raises(DataError, match="no manifest"):
        export_minari(tmp_path, "train", "maglev/x-v0", ref_episodes=0)
    with pytest.raises(DataError, match="no complete split 'test'"):
        export_minari(root / "data", "test", "maglev/x-v0", ref_episodes=0)


def test_minari_cli_help_lists_defaults():
    out = subprocess.run([sys.executable, "-m", "training.fdi", "minari", "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "--dataset-id" in out.stdout and "default: 20" in out.stdout
