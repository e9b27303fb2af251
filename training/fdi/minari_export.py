"""The labelled FDI episodes as a Minari dataset: ``python -m training.fdi minari``.

Usage::

    python -m training.fdi minari --data results/fdi-data --split train \\
        --dataset-id maglev/fdi-oracle-train-v0

reads one split of the Parquet dataset (:mod:`training.fdi.data`) and writes it with
Minari's own API (:class:`minari.data_collector.EpisodeBuffer`,
:func:`minari.create_dataset_from_buffers`) under ``MINARI_DATASETS_PATH`` (Minari's
default, ``~/.minari/datasets``, when unset); ``minari.load_dataset(<dataset id>)`` reads
it back. Per episode of ``L`` samples:

* ``observations`` ``(L, 3)``: the readings ``[gap, flux, current]`` the controller saw
  (noisy, faulty, as ``MaglevEMS-v0`` observes them);
* ``actions`` ``(L-1, 1)``: the flying policy's action, ``(u_cmd - u_o) / u_span``;
* ``rewards`` ``(L-1,)``: the env's reward of each step (from the true state);
* ``terminations`` / ``truncations``: the last step ended by termination (the suspension
  lost) or by the end of the episode;
* ``infos`` (``L`` entries each): ``time``, ``true_gap`` and the per-step fault labels
  ``fault_active_<sensor>`` (bool) and ``fault_label_<sensor>`` (fault type code, 0
  healthy; :func:`maglev_gym.faults.fault_type_name`) of ``gap``, ``flux``, ``current``.

Dataset metadata: the env spec (``MaglevEMS-v0``), ``algorithm_name`` (the flying
policy), a code permalink, ``ref_min_score`` / ``ref_max_score`` (the mean return of
``paper`` and of ``oracle-ftc`` on the split's first ``--ref-episodes`` episodes, where
those policies are registered; left out otherwise, and the description says so), and,
in the description and as extra keys of the metadata (``flying_policy``,
``reference_returns``, ``parquet_manifest_content_hash``, ``source_split``), the Parquet
manifest's content hash and the dataset's configuration.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.io import read_json_object
from training.fdi.episodes import DataError
from training.fdi.features import SENSORS
from training.fdi.parquet import load_split

__all__ = ["export_minari", "reference_return", "main", "MIN_POLICY", "MAX_POLICY"]

MIN_POLICY = "paper"
"""The policy whose mean return is ``ref_min_score`` (no fault tolerance)."""
MAX_POLICY = "oracle-ftc"
"""The policy whose mean return is ``ref_max_score`` (where it is registered)."""

_INFO_COLUMNS = ("time", "true_gap", *(f"fault_active_{s}" for s in SENSORS),
                 *(f"fault_label_{s}" for s in SENSORS))


def _flyer_name(flyer: str) -> str:
    if flyer == "oracle":
        return ("paper-ftc, sensors isolated by the ground truth after a random delay "
                "(oracle isolation)")
    return f"clf-ftc with the detector {flyer} (DAgger round; ground truth as fallback)"


def reference_return(spec: str, scenarios: Sequence[Any], seeds: Sequence[int],
                     dt: float) -> float | None:
    """Mean undiscounted return of policy ``spec`` on the episodes; ``None`` if ``spec``
    is not registered."""
    from maglev_gym.evaluation.registry import registered_policies
    from maglev_gym.evaluation.rollout import rollout_vector

    if spec not in registered_policies():
        return None
    from maglev_gym.evaluation.registry import make_policy

    n = len(seeds)
    steps = int(round(max(s.duration or 5.0 for s in scenarios) / dt)) + 2
    rew = np.zeros((n, steps))

    def observe(sample: Any) -> None:
        if sample.reward is not None and sample.k < steps:
            rew[:, sample.k] = np.nan_to_num(sample.reward)

    recs = rollout_vector(make_policy(spec, dt=dt), list(scenarios), list(seeds),
                          env_kwargs={"dt": dt}, observers=(observe,))
    returns = [rew[i, 1:len(r.t)].sum() for i, r in enumerate(recs)]
    return float(np.mean(returns))


def export_minari(data: str | Path, split: str, dataset_id: str, *, ref_episodes: int = 20,
                  max_episodes: int | None = None, overwrite: bool = False) -> Any:
    """Write ``split`` of the dataset in ``data`` as Minari dataset ``dataset_id``.

    Args:
        data: The Parquet dataset folder (``python -m training.fdi generate --out``).
        split: ``train``, ``val`` or ``test``.
        dataset_id: Minari id, ``namespace/name-v<version>`` (e.g. ``maglev/fdi-train-v0``).
        ref_episodes: Episodes of the split the reference returns are measured on (0:
            no reference scores).
        max_episodes: Export only the first episodes (``None``: all).
        overwrite: Replace an existing local dataset of that id.

    Returns:
        The :class:`minari.MinariDataset`.

    Raises:
        DataError: no such dataset or split, a bad id, or an existing dataset without
            ``overwrite``.
    """
    try:
        import minari
        from minari.data_collector import EpisodeBuffer
        from minari.dataset.minari_dataset import parse_dataset_id
    except ImportError as exc:
        raise DataError("the Minari export needs minari: pip install -c constraints.txt "
                        "-e '.[minari]'") from exc
    import gymnasium as gym

    import maglev_gym  # noqa: F401  (registers MaglevEMS-v0)
    from maglev_gym.params import EMSParams
    from maglev_gym.provenance import code_permalink, package_versions
    from maglev_gym.scenarios import Scenario

    data = Path(data)
    manifest_path = data / "manifest.json"
    if not manifest_path.is_file():
        raise DataError(f"{str(data)!r} holds no dataset (no manifest.json); run "
                        "`python -m training.fdi generate --out DIR` first")
    manifest = read_json_object(manifest_path, "dataset manifest", DataError)
    if not re.search(r"-v\d+$", str(dataset_id)):
        raise DataError(f"--dataset-id {dataset_id!r}: needs a version suffix, e.g. "
                        f"'{dataset_id}-v0'")
    try:
        _, _, version = parse_dataset_id(dataset_id)
    except Exception as exc:  # minari's own error type varies by version
        raise DataError(f"--dataset-id {dataset_id!r}: expected namespace/name-v<version>, "
                        f"e.g. 'maglev/fdi-train-v0' ({exc})") from exc
    if version is None:
        raise DataError(f"--dataset-id {dataset_id!r}: needs a version suffix, e.g. "
                        f"'{dataset_id}-v0'")
    if dataset_id in minari.list_local_datasets():
        if not overwrite:
            raise DataError(f"Minari dataset {dataset_id!r} exists already under "
                            f"{minari.storage.get_dataset_path()}; pass --overwrite or a new "
                            "version")
        minari.delete_dataset(dataset_id)
    steps, eps = load_split(data, split)
    dt = float(manifest.get("dt", 1e-3))
    env_spec = gym.spec("MaglevEMS-v0")
    u_span = float(env_spec.kwargs.get("u_span", 300.0)) if env_spec.kwargs else 300.0
    u_o = EMSParams().u_o
    cols = {c: steps.column(c).to_numpy(zero_copy_only=False) for c in steps.column_names}
    ep_rows = eps.to_pylist()
    if max_episodes is not None:
        ep_rows = ep_rows[:max_episodes]
    bounds = np.flatnonzero(np.diff(cols["episode"])) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [len(cols["episode"])]])
    by_id = {int(cols["episode"][a]): (a, b) for a, b in zip(starts, ends, strict=True)}
    buffers = []
    for row in ep_rows:
        a, b = by_id[int(row["episode"])]
        obs = np.stack([cols[f"{s}_reading"][a:b] for s in SENSORS], axis=1).astype(np.float64)
        act = ((cols["u_prev"][a + 1:b].astype(np.float64) - u_o) / u_span)[:, None]
        rew = np.nan_to_num(cols["reward"][a + 1:b].astype(np.float64)) \
            if "reward" in cols else np.full(b - a - 1, np.nan)
        lost = bool(row["lost"])
        term = np.zeros(b - a - 1, dtype=bool)
        trunc = np.zeros(b - a - 1, dtype=bool)
        (term if lost else trunc)[-1] = True
        # plain lists: Minari's arrow storage keeps them as 1-D columns
        infos = {c: np.asarray(cols[c][a:b]).tolist() for c in _INFO_COLUMNS}
        buffers.append(EpisodeBuffer(id=len(buffers), seed=int(row["env_seed"]),
                                     observations=obs, actions=act.astype(np.float32),
                                     rewards=rew, terminations=term, truncations=trunc,
                                     infos=infos))
    if not buffers:
        raise DataError(f"split {split!r} of {str(data)!r} has no episodes")
    flyer = str((manifest.get("config") or {}).get("flyer", "oracle"))
    refs: dict[str, float | None] = {}
    if ref_episodes > 0:
        chosen = ep_rows[:ref_episodes]
        scenarios = [Scenario.from_json(r["scenario"]) for r in chosen]
        seeds = [int(r["env_seed"]) for r in chosen]
        refs = {"min": reference_return(MIN_POLICY, scenarios, seeds, dt),
                "max": reference_return(MAX_POLICY, scenarios, seeds, dt)}
    notes = []
    if refs.get("min") is None or refs.get("max") is None:
        missing = [p for p, k in ((MIN_POLICY, "min"), (MAX_POLICY, "max"))
                   if refs.get(k) is None]
        notes.append(f"ref_min_score/ref_max_score left out: {missing} not measured "
                     f"({'not registered' if ref_episodes > 0 else '--ref-episodes 0'}).")
    else:
        notes.append(f"ref_min_score: mean return of {MIN_POLICY!r}, ref_max_score: of "
                     f"{MAX_POLICY!r}, on the split's first {len(chosen)} episodes.")
    description = " ".join([
        f"maglev-gym labelled FDI episodes, {split} split ({len(buffers)} episodes, "
        f"dt = {dt} s), flown by {_flyer_name(flyer)}.",
        "Observations: the sensor readings [gap m, flux T, current A]; actions: "
        "(u_cmd - u_o)/u_span; rewards: the env's; infos: time, true_gap, "
        "fault_active_<sensor>, fault_label_<sensor> (0 healthy).",
        f"Parquet manifest content hash {manifest.get('content_hash')}; dataset config "
        f"{manifest.get('config')}.", *notes])
    kw: dict[str, Any] = {}
    if refs.get("min") is not None and refs.get("max") is not None:
        kw = {"ref_min_score": refs["min"], "ref_max_score": refs["max"]}
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # eval_env / author left to defaults
        ds = minari.create_dataset_from_buffers(
            dataset_id, buffers, env=env_spec, algorithm_name=_flyer_name(flyer),
            code_permalink=code_permalink() or "", description=description,
            requirements=[f"maglev-gym=={package_versions()['maglev-gym']}"],
            data_format="arrow", **kw)
    ds.storage.update_metadata({
        "flying_policy": flyer,
        "reference_returns": {MIN_POLICY: refs.get("min"), MAX_POLICY: refs.get("max"),
                              "episodes": min(ref_episodes, len(ep_rows))},
        "parquet_manifest_content_hash": manifest.get("content_hash"),
        "source_split": split})
    return ds


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m training.fdi minari`` (module docstring); returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m training.fdi minari",
                                 description="Export one split of the labelled FDI dataset as "
                                             "a Minari dataset (under MINARI_DATASETS_PATH).",
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--data", required=True, metavar="DIR",
                    help="Parquet dataset folder (python -m training.fdi generate --out DIR)")
    ap.add_argument("--split", required=True, choices=("train", "val", "test"))
    ap.add_argument("--dataset-id", required=True, metavar="ID",
                    help="Minari id namespace/name-v<version>, e.g. maglev/fdi-train-v0")
    ap.add_argument("--ref-episodes", type=int, default=20, metavar="N",
                    help="episodes for the reference scores of paper / oracle-ftc (0: none)")
    ap.add_argument("--max-episodes", type=int, default=None, metavar="N",
                    help="export only the split's first N episodes (default: all)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    a = ap.parse_args(argv)
    try:
        ds = export_minari(a.data, a.split, a.dataset_id, ref_episodes=a.ref_episodes,
                           max_episodes=a.max_episodes, overwrite=a.overwrite)
    except DataError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    where = os.environ.get("MINARI_DATASETS_PATH", "~/.minari/datasets")
    print(f"wrote Minari dataset {a.dataset_id!r} ({ds.total_episodes} episodes, "
          f"{ds.total_steps} steps) under {where}; read it with "
          f"minari.load_dataset({a.dataset_id!r})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
