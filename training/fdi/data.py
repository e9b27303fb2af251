"""Generate the classifier dataset: labelled closed-loop episodes as Parquet.

``python -m training.fdi generate --out DIR [--train N --val N --test N]``

**The data loop.** Every chunk of episodes (:mod:`training.fdi.episodes`) is
flown at once on the native vector env, as the benchmark's own loop
(:func:`maglev_gym.evaluation.rollout.run_vector`, the loop of
:func:`~maglev_gym.evaluation.rollout.rollout_vector`) flies it, by the published
fault-tolerant controller whose FDI runs with ``external_isolation``
(:class:`baselines.fdi.FaultTolerantGap`): its residuals, Kalman estimate and
vote are the deployed ones, but the isolated set comes from the **ground
truth**, each faulty sensor added ``oracle_delay`` (0-50 ms, per episode) after
its fault's onset. Two loops give the same tables bit for bit (:data:`LOOPS`): the
fused one (:mod:`training.fdi.fused`, the default for this flyer: every sample of a
block of episodes in one compiled call) and the reference one (``run_vector`` itself,
the samples collected and isolated in one compiled call each,
:mod:`training.fdi.collect`; a detector flyer takes it). Why: with the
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
and ``fault_label_<sensor>`` (type code, 0 healthy) per sensor; ``true_gap``;
``reward``, the env's reward of the step into sample ``k`` (0 at ``k = 0``, as in the
benchmark's records).
**Per episode** (a second table): scenario JSON, fault type, sensor,
onset, severity, the second fault, plant and noise draws, seeds, oracle delay,
length, whether it was lost.

**Files.** ``DIR/<split>/steps-<chunk>.parquet`` and
``DIR/<split>/episodes-<chunk>.parquet`` (zstd, float32 signals; encoder settings:
:func:`write_parquet`), each written
atomically; ``DIR/config.json`` (written first: a rerun with another
configuration into the same folder is refused); ``DIR/manifest.json`` last
(schema, catalogue version, splits, seeds, package versions, a SHA-256 per
file and of all of them). A killed generation resumes: finished chunks are
kept, the rest generated. The same configuration gives the same bytes. Serially,
while a part flies, the previous one's tables are built, written and hashed on a writer
thread, and the next one's episodes are drawn and its vector env built and reset on
another (:class:`_WriteBehind`).
"""

from __future__ import annotations

import functools
import hashlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.controllers import STATE_FIELDS as CTRL_FIELDS
from maglev_gym.evaluation import run_vector
from maglev_gym.io import atomic_path, dumps_json, read_json_object, write_json
from maglev_gym.provenance import package_versions
from maglev_gym.scenarios import SPLITS, check_training_split
from training.fdi.collect import FLOATS as _FLOATS
from training.fdi.collect import SIG_COLS, SIGNALS, STEP_SCHEMA, collect_step, compact
from training.fdi.episodes import DataError, EpisodeConfig, EpisodeSpec, episode_spec
from training.fdi.features import SENSORS
from training.fdi.parquet import load_split

__all__ = ["GenerateConfig", "generate", "fly_chunk", "start_chunk", "write_part", "LOOPS",
           "ColumnBuffers", "SIGNALS", "STEP_SCHEMA", "load_split"]

LOOPS = ("fused", "reference")
"""Data loops of :func:`fly_chunk`: the oracle flyer's sample loop in compiled calls
(:mod:`training.fdi.fused`), or the benchmark's own loop with one compiled collection
call per sample (the reference; any flyer)."""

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
            check_training_split(s, "the classifier dataset (generate)")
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


class ColumnBuffers:
    """Columnar buffers that :func:`fly_chunk` reuses from part to part (pass the same
    object to each call): fresh memory costs a page fault per page on first touch (tens
    to hundreds of ms per 70 MB, one 256-episode part's columns).

    The fused loop's episode-major buffers (:meth:`padded`, two sets used in turn); the
    reference loop's sample-major ones (:meth:`collector`) and its table columns
    (:meth:`output`). The writer thread reads the previous part's table (zero-copy
    views of the columns) while the next part is flown: the fused loop flies into the
    other set; the reference loop calls ``before_reuse`` (:meth:`_WriteBehind._wait`)
    before its columns are overwritten, i.e. after the next part is flown, by when the
    write has normally finished.
    """

    def __init__(self, before_reuse: Any = None) -> None:
        self._col: tuple[np.ndarray, ...] | None = None
        self._out: tuple[np.ndarray, ...] | None = None
        self._padded: list[tuple[np.ndarray, ...] | None] = [None, None]
        self._turn = 0
        self._before_reuse = before_reuse

    @staticmethod
    def alloc(rows: int) -> tuple[np.ndarray, ...]:
        """Fresh ``(floats, active, label)`` buffers of ``rows`` rows
        (:mod:`training.fdi.collect`'s layout)."""
        return (np.empty((len(_FLOATS), rows), dtype=np.float32),
                np.empty((len(SENSORS), rows), dtype=bool),
                np.empty((len(SENSORS), rows), dtype=np.int8))

    def padded(self, rows: int) -> tuple[np.ndarray, ...]:
        """The next set of episode-major buffers, ``rows`` rows (the other set may still
        be being written)."""
        self._turn ^= 1
        o = self._padded[self._turn]
        if o is None or o[0].shape[1] < rows:
            o = self._padded[self._turn] = self.alloc(rows)
        return tuple(x[:, :rows] for x in o)

    def collector(self, n: int, steps: int) -> tuple[np.ndarray, ...]:
        """Sample-major buffers of ``steps`` samples of ``n`` envs (row ``k n + j``)."""
        c = self._col
        if c is None or c[0].shape[1] != steps * n:
            c = self._col = self.alloc(steps * n)
        return c

    def output(self, rows: int, capacity: int) -> tuple[np.ndarray, ...]:
        """Column buffers of ``rows`` rows (allocated for ``capacity``, at least ``rows``)."""
        if self._before_reuse is not None:
            self._before_reuse()
        o = self._out
        if o is None or o[0].shape[1] < rows:
            o = self._out = self.alloc(max(rows, capacity))
        return tuple(x[:, :rows] for x in o)


class _Collector:
    """``on_sample`` of :func:`~maglev_gym.evaluation.rollout.run_vector` (the reference
    loop): every stored column of every env and sample into preallocated sample-major
    buffers, and the oracle isolation (a faulty sensor isolated ``oracle_delay`` after
    its onset), in one compiled call per sample
    (:func:`~training.fdi.collect.collect_step`)."""

    def __init__(self, n: int, steps: int, u_o: float, u_span: float, delays: np.ndarray,
                 dt: float, gs0: int, buffers: ColumnBuffers | None = None) -> None:
        # every env's samples up to its episode's end are written (the rest is never read)
        self.cols, self.active, self.label = (buffers or ColumnBuffers()).collector(n, steps)
        self.u_last = np.full(n, u_o)
        self.u_o, self.u_span = float(u_o), float(u_span)
        self.delays = np.ascontiguousarray(delays, dtype=np.float64)
        self.dt, self.gs0 = float(dt), int(gs0)

    def __call__(self, k: int, obs: np.ndarray, info: dict[str, Any], action: np.ndarray,
                 state: np.ndarray, valid: np.ndarray, reward: np.ndarray) -> None:
        S = len(SENSORS)
        f64 = np.float64
        collect_step(k, np.ascontiguousarray(obs), np.asarray(info["time"], dtype=f64),
                     np.asarray(info["voltage"], dtype=f64),
                     np.asarray(info["true_gap"], dtype=f64), np.asarray(reward, dtype=f64),
                     np.ascontiguousarray(np.asarray(info["fault_active"], dtype=bool)[:, :S]),
                     np.ascontiguousarray(np.asarray(info["fault_label"])[:, :S]),
                     np.ascontiguousarray(np.asarray(info["fault_onset"], dtype=f64)[:, :S]),
                     state, self.gs0, SIG_COLS, action, self.u_last, self.u_o, self.u_span,
                     self.delays, self.dt, self.cols, self.active, self.label)


def _check_chunk(specs: Sequence[EpisodeSpec], loop: str) -> None:
    if loop not in LOOPS:
        raise DataError(f"loop = {loop!r} unknown; allowed: {LOOPS}")
    if not specs:
        raise DataError("a chunk needs at least one episode")
    seeds = [s.env_seed for s in specs]
    if seeds != list(range(seeds[0], seeds[0] + len(seeds))):
        raise DataError("a chunk's env seeds must be consecutive")


def start_chunk(specs: Sequence[EpisodeSpec], dt: float = 1e-3, flyer: str = "oracle",
                loop: str = "fused") -> tuple[Any, Any] | None:
    """The vector env of a chunk's fused loop, built and reset
    (:func:`training.fdi.fused.start_oracle`), for :func:`fly_chunk`'s ``started``;
    ``None`` where the chunk takes the reference loop (a detector flyer, or
    ``loop="reference"``). Python work alone: the serial data loop runs it for the next
    chunk on another thread while a chunk flies.

    Raises:
        DataError: as :func:`fly_chunk`.
    """
    _check_chunk(specs, loop)
    if flyer != "oracle" or loop != "fused":
        return None
    from training.fdi import fused

    return fused.start_oracle([s.scenario for s in specs], [s.env_seed for s in specs], dt)


def fly_chunk(specs: Sequence[EpisodeSpec], dt: float = 1e-3, flyer: str = "oracle",
              buffers: ColumnBuffers | None = None, loop: str = "fused",
              started: tuple[Any, Any] | None = None) -> tuple[Any, Any]:
    """Fly one chunk of episodes (consecutive env seeds) and build its two tables.

    Args:
        specs: The episodes.
        dt: Control period [s].
        flyer: See :class:`GenerateConfig`.
        buffers: Reused columnar buffers (:class:`ColumnBuffers`; the steps table is a view
            of them, valid until the next call with them, the fused loop's until the
            next two); ``None``: fresh ones.
        loop: ``"fused"`` (default): the oracle flyer's sample loop in compiled calls
            (:mod:`training.fdi.fused`); a detector flyer, and a chunk with a fault type
            stepped in Python, take the reference loop. ``"reference"``: the benchmark's
            :func:`~maglev_gym.evaluation.rollout.run_vector` with one compiled
            collection call per sample. Both give the same tables, bit for bit.
        started: :func:`start_chunk` of the same ``specs``, ``dt``, ``flyer`` and
            ``loop`` (its env is closed here); ``None``: the env is started here.

    Returns:
        ``(steps, episodes)`` as :class:`pyarrow.Table`.

    Raises:
        DataError: no episodes, env seeds not consecutive, or an unknown ``loop``.
    """
    return _tables(specs, *_fly_arrays(specs, dt, flyer, buffers, loop, started))


def _fly_arrays(specs: Sequence[EpisodeSpec], dt: float, flyer: str,
                buffers: ColumnBuffers | None, loop: str, started: tuple[Any, Any] | None
                ) -> tuple[np.ndarray, ...]:
    """:func:`fly_chunk`'s flight: ``(lengths, lost, floats, active, label)``, the
    columns in row order (views of ``buffers``)."""
    fuse = flyer == "oracle" and loop == "fused"
    try:
        _check_chunk(specs, loop)
        ftc = _oracle_ftc(float(dt)) if fuse else None
    except BaseException:
        if started is not None:
            started[0].close()
        raise
    if started is not None and not fuse:  # not this loop's env
        started[0].close()
        started = None
    seeds = [s.env_seed for s in specs]
    buffers = buffers or ColumnBuffers()
    n = len(specs)
    steps = max(int(round(s.scenario.duration / dt)) for s in specs) + 1
    delays = np.array([s.oracle_delay for s in specs])
    scenarios = [s.scenario for s in specs]
    flown = None
    if fuse:
        from training.fdi import fused

        floats, active, label = buffers.padded(n * steps)
        flown = fused.fly_oracle(ftc, scenarios, seeds, delays, dt, floats, active, label,
                                 steps, fused.BLOCK, started)
    if flown is not None:
        lengths, lost = flown
        rows = int(lengths.sum())
        floats, active, label = floats[:, :rows], active[:, :rows], label[:, :rows]
    else:
        if flyer == "oracle":
            from baselines.fdi import paper_ftc

            ctrl = paper_ftc(dt=dt, external_isolation=True)
        else:
            from training.fdi.policy import ClassifierFTC

            ctrl = ClassifierFTC(flyer, dt=dt)
        u_span = ctrl.u_span if flyer == "oracle" else ctrl.ctrl.u_span
        # the FDI's columns of the flyer's state rows (the controller's own columns first)
        col = _Collector(n, steps, ctrl.params.u_o, u_span, delays, dt, len(CTRL_FIELDS),
                         buffers)
        outcome = run_vector(ctrl, scenarios, seeds, col, env_kwargs={"dt": dt})
        lengths = np.array([o["length"] for o in outcome], dtype=np.int64)
        lost = np.array([o["terminated"] for o in outcome], dtype=bool)
        # rows in episode order, then step, from the sample-major buffers
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        floats, active, label = buffers.output(int(offsets[-1]), n * steps)
        compact(col.cols, col.active, col.label, offsets, floats, active, label)
    return lengths, lost, floats, active, label


@functools.lru_cache(maxsize=4)
def _oracle_ftc(dt: float) -> Any:
    """The fused loop's FTC (:func:`~baselines.fdi.paper_ftc` with ``external_isolation``),
    built once per control period: the loop reads its constants and initial state rows
    alone (the reference loop, which steps a policy object, builds its own), and building
    it solves the Kalman filter's Riccati equation."""
    from baselines.fdi import paper_ftc

    return paper_ftc(dt=dt, external_isolation=True)


def _tables(specs: Sequence[EpisodeSpec], lengths: np.ndarray, lost: np.ndarray,
            floats: np.ndarray, active: np.ndarray, label: np.ndarray) -> tuple[Any, Any]:
    """The steps table (zero-copy views of the float columns) and the episodes table."""
    import pyarrow as pa

    data: dict[str, Any] = {
        "episode": np.repeat(np.array([s.index for s in specs], dtype=np.int32), lengths),
        "step": np.concatenate([np.arange(m, dtype=np.int32) for m in lengths])}
    for i, name in enumerate(_FLOATS):
        data[name] = floats[i]
    for j, sname in enumerate(SENSORS):
        data[f"fault_active_{sname}"] = active[j]
    for j, sname in enumerate(SENSORS):
        data[f"fault_label_{sname}"] = label[j]
    schema = pa.schema([pa.field(n, pa.bool_() if t == "bool" else getattr(pa, t)(),
                                 nullable=False) for n, t in STEP_SCHEMA])
    step_table = pa.table(data, schema=schema)
    rows = [s.row() | {"steps": int(m), "lost": bool(x)}
            for s, m, x in zip(specs, lengths, lost, strict=True)]
    return step_table, pa.Table.from_pylist(rows)


def write_parquet(table: Any, path: Path) -> str:
    """Write ``table`` to ``path`` atomically (zstd, one row group up to 2^20 rows);
    returns the file's SHA-256 (hex).

    Encoder settings, each measured on a 256-episode part (729 k rows; CPU time of the
    write): no dictionary encoding (on noisy float columns it costs about 90 % of the
    write and makes the file larger); min/max statistics of the integer columns alone
    (the float ones' cost about 10 % of the write, and no reader filters on them); data
    pages of up to 8 MB instead of 1 MB (about 10 % less); the steps table's columns
    non-nullable (:func:`_tables`: no definition levels, about 25 % less); the float
    columns byte-stream-split (each value's four bytes in four streams: the exponent
    bytes compress, the noisy low bytes are left as they are) under zstd's fast level
    -5. Together, written to the file: zstd at its default level with none of these,
    45.8 MB in about 440 ms; these settings, 41.0 MB in about 200 ms (level -1:
    40.4 MB, about 30 ms more; LZ4, whose Parquet codec fewer readers take: 41.4 MB,
    about 30 ms less). Any of them reads back the same values
    (:func:`~training.fdi.parquet.load_split`).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    stats = [f.name for f in table.schema if pa.types.is_integer(f.type)]
    split = [f.name for f in table.schema if pa.types.is_floating(f.type)]
    with atomic_path(path) as tmp:  # (encoded into memory first it costs 2-3x: the
        # growing buffer's copies and fresh pages)
        pq.write_table(table, tmp, compression="zstd", compression_level=-5,
                       row_group_size=1 << 20, use_dictionary=False,
                       write_statistics=stats or False, data_page_size=8 << 20,
                       use_byte_stream_split=split or False)
        return _sha256(tmp)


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
    tables = _fly_part(part)
    _write_tables(part, *tables)
    return int(tables[0].num_rows)


def _part_specs(part: _Part) -> list[EpisodeSpec]:
    return [episode_spec(part.split, i, part.episode) for i in range(part.a, part.b)]


def _start_part(part: _Part) -> tuple[list[EpisodeSpec], tuple[Any, Any] | None]:
    """A part's episodes and its fused loop's env, started (:func:`start_chunk`)."""
    specs = _part_specs(part)
    return specs, start_chunk(specs, part.dt, part.flyer)


def _fly_part(part: _Part, buffers: ColumnBuffers | None = None,
              specs: list[EpisodeSpec] | None = None,
              started: tuple[Any, Any] | None = None) -> tuple[Any, Any]:
    return fly_chunk(_part_specs(part) if specs is None else specs, part.dt, part.flyer,
                     buffers, started=started)


def _write_tables(part: _Part, steps_t: Any, eps_t: Any) -> dict[str, str]:
    """Write a part's two files; returns their sha256 by path relative to the dataset."""
    stem = Path(part.out) / part.split
    stem.mkdir(parents=True, exist_ok=True)
    hashes = {}
    for name, table in ((f"steps-{part.index:05d}.parquet", steps_t),
                        (f"episodes-{part.index:05d}.parquet", eps_t)):
        hashes[str(Path(part.split) / name)] = write_parquet(table, stem / name)
    return hashes


def _build_and_write(part: _Part, specs: Sequence[EpisodeSpec],
                     flown: tuple[np.ndarray, ...]) -> dict[str, str]:
    return _write_tables(part, *_tables(specs, *flown))


class _WriteBehind:
    """:func:`write_part` for the serial backend with the writing off the stepping thread.

    Each part is flown on the caller's thread and its columns handed to one writer
    thread (pyarrow releases the GIL while it encodes and compresses), which builds its
    tables and writes them while the next part is flown; at most one part waits to be
    written. :meth:`close` waits for the
    last one (and raises what the writer raised). The files are those of
    :func:`write_part`; the writer also hashes them (:attr:`hashes`, sha256 by path
    relative to the dataset), so that the manifest need not read them again.

    The episodes of the part after the one called for (the next of ``parts``) are drawn,
    and its vector env built and reset (:func:`start_chunk`), on another thread while
    this one flies (the compiled loop releases the GIL).
    """

    def __init__(self, parts: Sequence[_Part] = ()) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(1, thread_name_prefix="parquet-writer")
        self._draw = ThreadPoolExecutor(1, thread_name_prefix="dataset-episodes")
        self._parts = list(parts)
        self._next: dict[int, Any] = {}  # (specs, started env) drawing, by position in parts
        self._pending: Any = None
        self._buffers = ColumnBuffers(before_reuse=self._wait)
        self.hashes: dict[str, str] = {}

    def __call__(self, part: _Part) -> int:
        i = next((j for j, p in enumerate(self._parts) if p is part), -1)
        drawn = self._next.pop(i, None)
        specs, started = drawn.result() if drawn is not None else (None, None)
        if 0 <= i < len(self._parts) - 1 and i + 1 not in self._next:
            self._next[i + 1] = self._draw.submit(_start_part, self._parts[i + 1])
        if specs is None:
            specs = _part_specs(part)
        flown = _fly_arrays(specs, part.dt, part.flyer, self._buffers, "fused", started)
        self._wait()
        # the tables (views of the columns; the episode rows' JSON) built on the writer
        self._pending = self._pool.submit(_build_and_write, part, specs, flown)
        return int(flown[0].sum())

    def _wait(self) -> None:
        if self._pending is not None:
            pending, self._pending = self._pending, None
            self.hashes.update(pending.result())

    def close(self) -> None:
        try:
            self._wait()
        finally:
            self._pool.shutdown(wait=True)
            self._draw.shutdown(wait=True, cancel_futures=True)
            for drawn in self._next.values():  # a part never flown: its env closed
                if drawn.done() and not drawn.cancelled() and drawn.exception() is None:
                    started = drawn.result()[1]
                    if started is not None:
                        started[0].close()
            self._next.clear()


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
    fn: Any = _WriteBehind(todo) if backend == "serial" else write_part
    try:
        n_steps = sum(map_chunks(fn, todo, backend=backend, progress=progress,
                                 desc="dataset chunks")) if todo else 0
    finally:
        if isinstance(fn, _WriteBehind):
            fn.close()
    wall = time.perf_counter() - t0
    files = sorted(p for p in out.rglob("*.parquet"))
    written = fn.hashes if isinstance(fn, _WriteBehind) else {}  # hashed by the writer
    hashes = {}
    for p in files:
        rel = str(p.relative_to(out))
        hashes[rel] = written.get(rel) or _sha256(p)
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
