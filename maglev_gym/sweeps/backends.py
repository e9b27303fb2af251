"""Where a sweep's chunks run: :class:`SerialBackend` (this process) or :class:`RayBackend`.

A backend runs ``fn(item)`` for every item of a list and yields ``(index, result)`` as
each finishes (any order); :func:`maglev_gym.sweeps.map_chunks` puts them back in
chunk order, so which backend ran a chunk never shows in the output.

:class:`RayBackend` imports Ray only when it first runs something (the core install
has no Ray: ``pip install -e ".[ray]"``). Each chunk is one Ray task
(``num_cpus=1``); a task whose worker process dies (killed, out of memory, a node
lost) is re-run up to ``max_retries`` times (Ray's ``max_retries``); an exception
*raised* by ``fn`` is not retried unless ``retry_exceptions`` says so (it is the
same on every try for a deterministic chunk) and ends the sweep with that error.

With ``address=None`` it starts a local Ray (:func:`start_local_ray`) that listens on
this machine only and is shut down by :meth:`RayBackend.close`; with an address
(``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``) it connects to that cluster
and only disconnects. A Ray already initialised in this process (e.g. a test's
fixture) is used as it is and left running.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, runtime_checkable

from maglev_gym.errors import MaglevGymError

__all__ = ["BACKENDS", "RAY_INSTALL_HINT", "SweepError", "Backend", "SerialBackend",
           "RayBackend", "make_backend", "import_ray", "start_local_ray", "is_loopback"]

BACKENDS: tuple[str, ...] = ("serial", "ray")
"""The backend names of ``--backend``."""

RAY_INSTALL_HINT = 'pip install -c constraints.txt -e ".[ray]"'

_LOOPBACK = "127.0.0.1"


class SweepError(MaglevGymError, ValueError):
    """Bad sweep argument (backend, address, chunk size, work dir) or Ray missing."""


@runtime_checkable
class Backend(Protocol):
    """Runs a function over items; what :func:`~maglev_gym.sweeps.map_chunks` needs."""

    name: str

    def imap_unordered(self, fn: Callable[[Any], Any], items: Sequence[Any]
                       ) -> Iterator[tuple[int, Any]]:
        """Yield ``(index into items, fn(item))`` once per item, as each finishes."""
        ...

    def close(self) -> None:
        """Release what the backend started (a local Ray); idempotent."""
        ...


class SerialBackend:
    """Every chunk in this process, in order (the reference for the other backends)."""

    name = "serial"

    def imap_unordered(self, fn: Callable[[Any], Any], items: Sequence[Any]
                       ) -> Iterator[tuple[int, Any]]:
        """``(i, fn(items[i]))`` for ``i = 0, 1, ...``."""
        for i, item in enumerate(items):
            yield i, fn(item)

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self) -> SerialBackend:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def import_ray() -> Any:
    """The ``ray`` module.

    Raises:
        SweepError: Ray is not installed (the message gives the install command).
    """
    try:
        return importlib.import_module("ray")
    except ImportError as exc:
        raise SweepError(f"--backend ray needs Ray, which is not installed ({exc}); install "
                         f"the extra: {RAY_INSTALL_HINT}") from exc


def is_loopback(address: str) -> bool:
    """Whether a Ray address (``HOST:PORT``, ``ray://HOST:PORT``) names this machine's
    loopback interface (``127.x.x.x``, ``localhost``, ``::1``)."""
    host = address.split("://", 1)[-1].rsplit(":", 1)[0].strip("[]").lower()
    return host == "localhost" or host.startswith("127.") or host == "::1"


def _loopback_ray() -> Any:
    """The ``ray`` module with its cluster mode off: loopback addresses stay loopback (Ray
    rewrites them to the machine's outward address on Linux otherwise). The switch is read
    when Ray is imported, so it is also set in an already imported Ray."""
    already = "ray" in sys.modules
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    ray = import_ray()
    if already:
        constants = importlib.import_module("ray._private.ray_constants")
        setattr(constants, "ENABLE_RAY_CLUSTER", False)  # noqa: B010 (a module's flag)
    return ray


def _find_auto() -> str | None:
    """The address ``"auto"`` stands for (``RAY_ADDRESS``, the cluster ``ray start`` or
    another process runs on this machine), found the way Ray finds it; ``None`` if not."""
    try:
        services = importlib.import_module("ray._private.services")
        found = services.get_ray_address_from_environment("auto", None)
    except Exception:  # Ray's internals moved: let ray.init look it up
        return None
    return found if isinstance(found, str) and found != "auto" else None


def start_local_ray(num_cpus: int | None = None, **init_kwargs: Any) -> Any:
    """Start a Ray instance on this machine that listens on the loopback address only.

    * Every Ray process (GCS, raylet, workers, the dashboard where installed:
      ``ray[default]``) binds ``127.0.0.1``: Ray resolves a loopback node address to
      the machine's outward address on Linux unless its cluster mode is off, so this
      sets ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` for the processes it starts (and
      the same switch in an already imported Ray), and passes
      ``_node_ip_address="127.0.0.1"``, ``dashboard_host="127.0.0.1"``.
    * Token authentication on (``RAY_AUTH_MODE=token`` unless already set; Ray >= 2.52
      has it, >= 2.59 turns it on by default for local instances): ``ray.init``
      generates the token (``~/.ray/auth_token``) and every client must present it.
      Ray reads the mode when it is imported, so it is set only if Ray is not imported
      yet (the CLIs import it here); otherwise Ray's own default holds (token from 2.59).
    * Workers at the driver's priority (``RAY_worker_niceness=0`` unless already set):
      Ray starts its workers at niceness 15 by default, so on a machine where anything
      else runs they get a small share of the CPU and a sweep on Ray can take longer
      than the same sweep in one process at normal priority.

    Args:
        num_cpus: CPUs Ray may use (``None``: all of this machine's).
        init_kwargs: More ``ray.init`` keyword arguments (e.g. ``runtime_env``).

    Returns:
        The ``ray`` module, initialised.

    Raises:
        SweepError: Ray not installed, or ``num_cpus`` not an integer >= 1.
    """
    if num_cpus is not None and (isinstance(num_cpus, bool) or not isinstance(num_cpus, int)
                                 or num_cpus < 1):
        raise SweepError(f"num_cpus = {num_cpus!r}: must be None or an integer >= 1")
    if "ray" not in sys.modules:  # Ray reads its auth mode when imported: a later setting
        os.environ.setdefault("RAY_AUTH_MODE", "token")  # would split driver and GCS
    os.environ.setdefault("RAY_worker_niceness", "0")  # read by the raylet it starts
    ray = _loopback_ray()
    kwargs = {"include_dashboard": None, "dashboard_host": _LOOPBACK,
              "_node_ip_address": _LOOPBACK, "log_to_driver": True, **init_kwargs}
    ray.init(num_cpus=num_cpus, **kwargs)
    return ray


class RayBackend:
    """Chunks as Ray tasks (module docstring).

    Args:
        address: Cluster address for ``ray.init(address=...)`` (``"auto"``: the cluster
            started on this machine with ``ray start``); ``None``: start a local Ray
            listening on this machine only (:func:`start_local_ray`).
        num_cpus: CPUs of a local Ray this backend starts (``None``: all).
        max_retries: Re-runs of a task whose worker died (integer >= 0).
        retry_exceptions: Also re-run a task that raised: ``False``, ``True`` or a list
            of exception types (Ray's ``retry_exceptions``).
        task_options: More ``.options(...)`` of each task (e.g. ``{"num_cpus": 2}``).
        init_kwargs: More ``ray.init`` keyword arguments.

    Raises:
        SweepError: Ray not installed, a bad ``max_retries`` or ``address``.
    """

    name = "ray"

    def __init__(self, address: str | None = None, *, num_cpus: int | None = None,
                 max_retries: int = 3, retry_exceptions: bool | list[type] = False,
                 task_options: dict[str, Any] | None = None,
                 init_kwargs: dict[str, Any] | None = None) -> None:
        if importlib.util.find_spec("ray") is None:
            raise SweepError("--backend ray needs Ray, which is not installed; install the "
                             f"extra: {RAY_INSTALL_HINT}")
        if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
            raise SweepError(f"max_retries = {max_retries!r}: must be an integer >= 0")
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise SweepError(f"address = {address!r}: give a cluster address such as 'auto', "
                             "'HOST:6379' or 'ray://HOST:10001', or None for a local Ray")
        self.address = address
        self.num_cpus = num_cpus
        self.max_retries = max_retries
        self.retry_exceptions = retry_exceptions
        self.task_options = dict(task_options or {})
        self.init_kwargs = dict(init_kwargs or {})
        self.ray: Any = None
        self.owns = False  # this backend initialised Ray (and so shuts it down)

    def connect(self) -> Any:
        """Initialise Ray once (module docstring); returns the ``ray`` module."""
        if self.ray is not None:
            return self.ray
        ray = import_ray()
        if ray.is_initialized():
            self.ray = ray
            return ray
        if self.address is None:
            start_local_ray(self.num_cpus, **self.init_kwargs)
        else:
            address = _find_auto() or "auto" if self.address == "auto" else self.address
            if is_loopback(address):  # a loopback-only cluster (start_local_ray's)
                ray = _loopback_ray()
            ray.init(address=address, **self.init_kwargs)
        self.ray, self.owns = ray, True
        return ray

    def imap_unordered(self, fn: Callable[[Any], Any], items: Sequence[Any]
                       ) -> Iterator[tuple[int, Any]]:
        """Submit every item as a task; yield ``(index, result)`` as tasks finish.

        A task that still fails after its retries raises here (Ray's
        ``RayTaskError`` is also an instance of the task's own exception type); the
        tasks not yet finished are cancelled.
        """
        ray = self.connect()
        options = {"num_cpus": 1, "max_retries": self.max_retries,
                   "retry_exceptions": self.retry_exceptions, **self.task_options}
        task = ray.remote(call).options(**options)
        fn_ref = ray.put(fn)  # any picklable callable (a function, a partial, an object)
        refs = [task.remote(fn_ref, item) for item in items]
        index = {ref: i for i, ref in enumerate(refs)}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    yield index[ref], ray.get(ref)
        finally:
            for ref in pending:
                ray.cancel(ref, force=False)

    def close(self) -> None:
        """Shut down the Ray this backend started (a cluster is only disconnected)."""
        if self.ray is not None and self.owns:
            self.ray.shutdown()
        self.ray, self.owns = None, False

    def __enter__(self) -> RayBackend:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def call(fn: Callable[[Any], Any], item: Any) -> Any:
    """``fn(item)``: the body of every Ray task (``fn`` travels as an argument)."""
    return fn(item)


def make_backend(name: str | Backend, address: str | None = None, **kwargs: Any) -> Backend:
    """A backend by name (``"serial"``, ``"ray"``), or ``name`` itself if it is one.

    Args:
        name: Backend name or instance.
        address: Ray cluster address (``ray`` only; ``None``: a local Ray).
        kwargs: More :class:`RayBackend` arguments.

    Raises:
        SweepError: unknown name (the message lists :data:`BACKENDS`), an address for
            the serial backend, or Ray missing.
    """
    if isinstance(name, Backend) and not isinstance(name, str):
        return name
    if name == "serial":
        if address is not None:
            raise SweepError(f"address {address!r} given for the serial backend: an address "
                             "needs backend 'ray'")
        return SerialBackend()
    if name == "ray":
        return RayBackend(address, **kwargs)
    raise SweepError(f"unknown backend {name!r}; the backends are {list(BACKENDS)}")
