"""Generate the classifier dataset: labelled closed-loop episodes as Parquet.

``python -m training.fdi generate --out DIR [--train N --val N --test N]``

**The data loop.** Every chunk of episodes (:mod:`training.fdi.episodes`) is
flown at once on the native vector env through the benchmark's own loop
(:func:`maglev_gym.evaluation.rollout_vector`) by the published
fault-tolerant controller whose FDI runs with ``external_isolation``
(:class:`baselines.fdi.FaultTolerantGap`): its residuals, Kalman estimate and
vote are the deployed ones, but the isolated set comes from the **ground
truth**, each faulty sensor added ``oracle_delay`` (0-50 ms, per episode) after
its fault's onset (a step observer, :class:`OracleIsolation`). Why: with the
voting FDI in the loop a drift-flux episode is lost within about 0.3 s of a
wrong isolation, so its residuals after that would be those of a crashing
loop, which no deployed detector sees; with the oracle the faulty episodes
stay suspended, and the random delay keeps the residuals of the loop before
any isolation (the ones a detector must act on) in the data as well; longer
delays lose most flux-fault episodes (the flux reading feeds the inner loop
directly: measured with 0-0.3 s, 23 of 128 lost, most 70-200 ms after onset). The
closed-loop comparison (``clf-ftc`` against ``paper-ftc``,
:mod:`training.fdi.evaluate`) does not depend on this choice: it runs the
loop with the learned isolation, on episodes of its own.

**Stored per step** (one row per sample ``k``, episode order then ``k``):
``episode``, ``step``, ``time``; the readings ``gap_reading``, ``flux_reading``,
``current_reading``; ``u_prev`` (the voltage applied over the last period, as
the controller computed it) and ``voltage`` (the amplifier's output, ground
truth); every FDI signal (:meth:`baselines.fdi.FaultTolerantGap.signals`:
measured / estimated / calculated gap, the smoothed residuals, the circuit
residuals, the resistance estimate); the labels ``fault_active_<sensor>``
and ``fault_label_<sensor>`` (type code, 0 healthy) per sensor; ``true_gap``.
**Per episode** (a second table): scenario JSON, fault type, sensor,
onset, severity, the second fault, plant and noise draws, seeds, oracle delay,
length, whether it was lost.

**Files.** ``DIR/<split>/steps-<chunk>.parquet`` and
``DIR/<split>/episodes-<chunk>.parquet`` (zstd, float32 signals), each written
atomically; ``DIR/config.json`` (written first: a rerun with another
configuration into the same folder is refused); ``DIR/manifest.json`` last
(schema, catalogue version, splits, seeds, package versions, a SHA-256 per
file and of all of them). A killed generation resumes: finished chunks are
kept, the rest generated. The same configuration gives the same bytes.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.evaluation import StepSample, rollout_vector
from maglev_gym.io import atomic_path, dumps_json, read_json_object, write_json
from maglev_gym.provenance import package_versions
from maglev_gym.scenarios import SPLITS
from training.fdi.episodes import DataError, EpisodeConfig, EpisodeSpec, episode_spec
from training.fdi.features import SENSORS
from training.fdi.parquet import load_split

__all__ = ["GenerateConfig", "OracleIsolation", "generate", "fly_chunk", "write_part",
           "SIGNALS", "STEP_SCHEMA", "load_split"]

SIGNALS: tuple[str, ...] = (
    "gap_measured", "gap_estimated", "gap_calculated", "gap_used", "flux_used",
    "residual_me", "residual_mc", "residual_ec", "residual_circuit",
    "residual_circuit_flux_free", "residual_circuit_current_free", "R_estimate",
)
"""FDI signals stored per step (:meth:`baselines.fdi.FaultTolerantGap.signals`)."""

_FLOATS = ("time", "gap_reading", "flux_reading", "current_reading", "u_prev", "voltage",
           *SIGNALS, "true_gap")
STEP_SCHEMA: tuple[tuple[str, str], ...] = (
    ("episode", "int32"), ("step", "int32"),
    *((c, "float32") for c in _FLOATS),
    *((f"fault_active_{s}", "bool") for s in SENSORS),
    *((f"fault_label_{s}", "int8") for s in SENSORS),
)
"""Columns of the steps table and their types."""

CATALOGUE_VERSION = 1
PACKAGES = ("maglev-gym", "numpy", "numba", "gymnasium", "pyarrow", "torch")
"""Distributions whose versions the dataset manifest and a trained model record."""


@dataclass(frozen=True)
class GenerateConfig:
    """What ``generate`` writes.

    Attributes:
        episodes: Episodes per split.
        chunk_size: Episodes per vector run and per Parquet file.
        episode: How episodes are drawn (:class:`~training.fdi.episodes.EpisodeConfig`).
        flyer: ``"oracle"`` (the published FTC with ground-truth isolation after the
            oracle delay) or a detector folder: ``clf-ftc`` with that detector flies
            the loop and the ground truth isolates a faulty sensor only where it
            has not done so itself within the oracle delay (a DAgger round: the
            data then hold the residuals of the loop the detector is deployed in).
    """

    episodes: dict[str, int] = field(
        default_factory=lambda: {"train": 1024, "val": 256, "test": 512})
    chunk_size: int = 256
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    flyer: str = "oracle"

    def __post_init__(self) -> None:
        for s, n in self.episodes.items():
            if s not in SPLITS or isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise DataError(f"episodes {self.episodes!r}: keys among {SPLITS}, "
                                "values integers >= 0")
        if isinstance(self.chunk_size, bool) or not isinstance(self.chunk_size, int) \
                or not 1 <= self.chunk_size <= 4096:
            raise DataError(f"chunk_size = {self.chunk_size!r} must be an integer in [1, 4096]")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON)."""
        return {"episodes": dict(self.episodes), "chunk_size": self.chunk_size,
                "episode": self.episode.to_dict(), "flyer": self.flyer}


class OracleIsolation:
    """Step observer: isolates each faulty sensor ``delay`` after its onset (ground truth).

    Args:
        controller: The :class:`~baselines.fdi.FTCController` flying the loop, its FDI
            with ``external_isolation=True``.
        delays: ``(n_envs,)`` oracle delay per env [s].
        dt: Control period [s].
    """

    def __init__(self, controller: Any, delays: np.ndarray, dt: float) -> None:
        self.controller = controller
        self.delays = np.asarray(delays, dtype=np.float64)[:, None]
        self.dt = float(dt)

    def __call__(self, sample: StepSample) -> None:
        onset = np.asarray(sample.info["fault_onset"], dtype=np.float64)[:, : len(SENSORS)]
        active = np.asarray(sample.info["fault_active"], dtype=bool)[:, : len(SENSORS)]
        due = active & (sample.k * self.dt >= onset + self.delays)
        if due.any():
            self.controller.fdi.isolate(self.controller.gap_source_state(), due)


class _Collector:
    """Step observer: every stored column of every env and sample."""

    def __init__(self, n: int, steps: int, u_o: float, u_span: float) -> None:
        self.cols = {c: np.zeros((n, steps), dtype=np.float32) for c in _FLOATS}
        self.active = np.zeros((n, steps, len(SENSORS)), dtype=bool)
        self.label = np.zeros((n, steps, len(SENSORS)), dtype=np.int8)
        self.u_last = np.full(n, u_o)
        self.u_o, self.u_span = u_o, u_span

    def __call__(self, s: StepSample) -> None:
        k, c = s.k, self.cols
        if k >= c["time"].shape[1]:
            return
        c["time"][:, k] = np.asarray(s.info["time"])
        for j, name in enumerate(("gap_reading", "flux_reading", "current_reading")):
            c[name][:, k] = s.obs[:, j]
        c["u_prev"][:, k] = self.u_last
        c["voltage"][:, k] = np.asarray(s.info["voltage"])
        c["true_gap"][:, k] = np.asarray(s.info["true_gap"])
        for name in SIGNALS:
            c[name][:, k] = s.signals[name]
        self.active[:, k] = np.asarray(s.info["fault_active"])[:, : len(SENSORS)]
        self.label[:, k] = np.asarray(s.info["fault_label"])[:, : len(SENSORS)]
        self.u_last = self.u_o + self.u_span * s.action[:, 0]


def fly_chunk(specs: Sequence[EpisodeSpec], dt: float = 1e-3, flyer: str = "oracle"
              ) -> tuple[Any, Any]:
    """Fly one chunk of episodes (consecutive env seeds) and build its two tables.

    Args:
        specs: The episodes.
        dt: Control period [s].
        flyer: See :class:`GenerateConfig`.

    Returns:
        ``(steps, episodes)`` as :class:`pyarrow.Table`.
    """
    import pyarrow as pa

    from baselines.fdi import paper_ftc

    seeds = [s.env_seed for s in specs]
    if seeds != list(range(seeds[0], seeds[0] + len(seeds))):
        raise DataError("a chunk's env seeds must be consecutive")
    if flyer == "oracle":
        ctrl = paper_ftc(dt=dt, external_isolation=True)
    else:
        from training.fdi.policy import ClassifierFTC

        ctrl = ClassifierFTC(flyer, dt=dt)
    steps = max(int(round(s.scenario.duration / dt)) for s in specs) + 1
    u_span = ctrl.u_span if flyer == "oracle" else ctrl.ctrl.u_span
    col = _Collector(len(specs), steps, ctrl.params.u_o, u_span)
    oracle = OracleIsolation(ctrl, np.array([s.oracle_delay for s in specs]), dt)
    recs = rollout_vector(ctrl, [s.scenario for s in specs], seeds, env_kwargs={"dt": dt},
                          record_signals=False, observers=(col, oracle))
    lengths = np.array([len(r.t) for r in recs])
    keep = np.arange(steps)[None, :] < lengths[:, None]
    ep_ids = np.repeat(np.array([s.index for s in specs], dtype=np.int32), lengths)
    data: dict[str, Any] = {"episode": ep_ids,
                            "step": np.concatenate([np.arange(n, dtype=np.int32)
                                                    for n in lengths])}
    for name in _FLOATS:
        data[name] = col.cols[name][keep]
    for j, sname in enumerate(SENSORS):
        data[f"fault_active_{sname}"] = col.active[..., j][keep]
    for j, sname in enumerate(SENSORS):
        data[f"fault_label_{sname}"] = col.label[..., j][keep]
    schema = pa.schema([(n, pa.bool_() if t == "bool" else getattr(pa, t)())
                        for n, t in STEP_SCHEMA])
    step_table = pa.table(data, schema=schema)
    rows = [s.row() | {"steps": int(n), "lost": bool(r.terminated)}
            for s, n, r in zip(specs, lengths, recs, strict=True)]
    ep_table = pa.Table.from_pylist(rows)
    return step_table, ep_table


def write_parquet(table: Any, path: Path) -> None:
    import pyarrow.parquet as pq

    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd", row_group_size=1 << 20)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class _Part:
    """One chunk of the dataset: episodes ``a .. b-1`` of ``split`` -> its two part files."""

    split: str
    a: int
    b: int
    index: int
    out: str
    episode: EpisodeConfig
    dt: float
    flyer: str


def write_part(part: _Part) -> int:
    """Fly and write one part (module level: a Ray worker runs it); returns its rows.

    Files are named by the part and written atomically, the episodes table last (its
    presence marks the part done), so a re-run task overwrites rather than adds.
    """
    stem = Path(part.out) / part.split
    stem.mkdir(parents=True, exist_ok=True)
    specs = [episode_spec(part.split, i, part.episode) for i in range(part.a, part.b)]
    steps_t, eps_t = fly_chunk(specs, part.dt, part.flyer)
    write_parquet(steps_t, stem / f"steps-{part.index:05d}.parquet")
    write_parquet(eps_t, stem / f"episodes-{part.index:05d}.parquet")
    return int(steps_t.num_rows)


def generate(out: str | Path, config: GenerateConfig | None = None, progress: bool = True,
             dt: float = 1e-3, backend: Any = "serial") -> dict[str, Any]:
    """Write the dataset to ``out`` (module docstring); resume what a killed run left.

    Args:
        out: Dataset folder.
        config: What to write.
        progress: Progress bar over chunks.
        dt: Control period [s].
        backend: Where the chunks run (:func:`maglev_gym.sweeps.map_chunks`: ``"serial"``,
            ``"ray"`` or a backend object); the files are the same bytes either way.

    Returns:
        The manifest (also written to ``out/manifest.json``).

    Raises:
        DataError: ``out`` holds a dataset of another configuration.
    """
    from maglev_gym.sweeps import map_chunks

    cfg = config or GenerateConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / "config.json"
    if cfg_path.exists():
        old = read_json_object(cfg_path, "dataset config", DataError)
        if old != _jsonable(cfg.to_dict()):
            raise DataError(f"{out} holds a dataset of another configuration ({cfg_path}); "
                            "use a new folder")
    else:
        write_json(cfg.to_dict(), cfg_path)
    parts = [_Part(split, a, min(a + cfg.chunk_size, n), a // cfg.chunk_size, str(out),
                   cfg.episode, dt, cfg.flyer)
             for split, n in cfg.episodes.items() for a in range(0, n, cfg.chunk_size)]
    todo = [p for p in parts
            if not ((out / p.split / f"steps-{p.index:05d}.parquet").exists()
                    and (out / p.split / f"episodes-{p.index:05d}.parquet").exists())]
    t0 = time.perf_counter()
    n_steps = sum(map_chunks(write_part, todo, backend=backend, progress=progress,
                             desc="dataset chunks")) if todo else 0
    wall = time.perf_counter() - t0
    files = sorted(p for p in out.rglob("*.parquet"))
    hashes = {str(p.relative_to(out)): _sha256(p) for p in files}
    manifest = {
        "format": "maglev-gym classifier dataset v1",
        "catalogue_version": CATALOGUE_VERSION,
        "config": cfg.to_dict(),
        "splits": {s: {"episodes": n, "chunks": math.ceil(n / cfg.chunk_size)}
                   for s, n in cfg.episodes.items()},
        "schema": {"steps": dict(STEP_SCHEMA), "signals": list(SIGNALS)},
        "dt": dt,
        "packages": package_versions(PACKAGES),
        "files": hashes,
        "content_hash": hashlib.sha256(dumps_json(hashes).encode()).hexdigest(),
        "generated_steps_this_run": n_steps,
        "wall_s_this_run": wall,
    }
    write_json(manifest, out / "manifest.json")
    return manifest


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    import json

    return json.loads(dumps_json(d))
