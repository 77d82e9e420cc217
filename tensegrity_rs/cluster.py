"""Ray execution: dataset shards and the Table-1 grid as Ray tasks (the ``cluster`` extra).

Nothing here changes a result: a shard task calls the function the single-process path
calls (:func:`tensegrity_rs.generate_pool` / :func:`tensegrity_rs.label_openings` with
``shard="I/N"``) and a grid task calls :func:`tensegrity_rs.cli_train.train_task`, which
the single-process ``tensegrity train`` runs too; seeds come from the job, never from the
worker or the order, so the results equal the single-process run's. Tasks return their
results through Ray's object store and the driver writes them, so the workers need no
shared file system. What every task needs (the structure, the pool, the training arrays)
is put into the object store once and passed by reference.

``import tensegrity_rs`` never imports this module, and this module imports Ray only when
it is used: without Ray the package works as before, and the Ray paths say
``pip install tensegrity_rs[cluster]``. See docs/cluster.md.

Example:
    >>> import tensegrity_rs as tr
    >>> from tensegrity_rs import cluster
    >>> with cluster.session(num_cpus=1):  # doctest: +SKIP
    ...     parts = cluster.map_shards(tr.generate_pool, tr.six_bar(), 1000, shards=4, seed=0)
    ...     tr.datasets.write_folder("pool", 4, parts)
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import ModuleType
from typing import Any

from tensegrity_rs import _core

INSTALL_HINT = "pip install tensegrity_rs[cluster]"
FAULT_MARKER_ENV = "TENSEGRITY_RS_FAULT_MARKER"
"""Fault injection for the tests only: when this variable names a file that does not exist
yet, the first task to finish its work creates it and kills its worker (``os._exit(1)``)
before its result is returned, as a machine dying mid-task would; Ray retries the task
(``max_retries``) and the retry runs normally. Read in the driver when tasks are
submitted."""
MAX_RETRIES = 3
"""Retries of a task whose worker died (Ray's ``max_retries``)."""
CONNECT_TIMEOUT_S = 5.0

_Error = _core.TensegrityInputError


def require_ray() -> ModuleType:
    """The ``ray`` module, or a TensegrityInputError saying how to install it.

    Example:
        >>> require_ray().__name__  # doctest: +SKIP
        'ray'
    """
    try:
        import ray
    except ImportError as e:
        raise _Error(f"--ray: Ray is not installed ({e}); {INSTALL_HINT}") from None
    return ray


def _host_port(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``HOST:PORT`` or ``ray://HOST:PORT``, else None."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    return (host, int(port)) if sep and host and port.isdigit() else None


def looks_like_address(text: str) -> bool:
    """Whether ``text`` is written as a Ray address (``auto``, ``local``, ``HOST:PORT``,
    ``ray://...``) rather than an output path; needs no Ray.

    Example:
        >>> looks_like_address("10.0.0.1:6379"), looks_like_address("runs/pool")
        (True, False)
    """
    return text in ("auto", "local") or text.startswith("ray://") or _host_port(text) is not None


def _check_reachable(address: str) -> None:
    """Fails fast, naming the address, where nothing listens at ``host:port`` (Ray itself
    would retry for a minute and more); ``auto`` is Ray's to resolve."""
    if address == "auto":
        return
    found = _host_port(address)
    if found is None:
        raise _Error(
            f"--ray: {address!r} is not a Ray cluster address (expected HOST:PORT, e.g. "
            "10.0.0.1:6379 from `ray start --head`, ray://HOST:10001, or auto)"
        )
    try:
        socket.create_connection(found, timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise _Error(
            f"--ray: cannot reach a Ray cluster at {address} ({e}); start one with "
            "`ray start --head` on the head node and pass the address it prints"
        ) from None


@contextmanager
def session(address: str | None = None, *, num_cpus: int | None = None) -> Iterator[ModuleType]:
    """Ray for the duration of a job: the running instance if this process has one, else
    the cluster at ``address`` (``HOST:PORT`` of ``ray start --head``, ``ray://HOST:PORT``
    or ``auto``; ``None`` reads ``RAY_ADDRESS``), else (or for ``"local"``) a new local
    instance of ``num_cpus`` CPUs (default: all) started for the job and stopped after it
    (no dashboard).

    Example:
        >>> with session(num_cpus=1) as ray:  # doctest: +SKIP
        ...     ray.cluster_resources()["CPU"]
        1.0
    """
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    address = address or os.environ.get("RAY_ADDRESS") or "local"
    if address == "local":  # a new instance, whatever Ray would find otherwise
        cpus = num_cpus or os.cpu_count() or 1
        kwargs: dict[str, Any] = {"address": "local", "num_cpus": cpus, "include_dashboard": False}
    else:
        _check_reachable(address)
        kwargs = {"address": address}
    try:
        ray.init(**kwargs, log_to_driver=False, configure_logging=False)
    except (ConnectionError, RuntimeError, ValueError) as e:
        where = "a local Ray instance" if address == "local" else f"the Ray cluster at {address}"
        raise _Error(f"--ray: cannot start or join {where} ({e})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _die_once(marker: str | None) -> None:
    """The fault injection of :data:`FAULT_MARKER_ENV`: the first task to claim the
    marker file dies with its worker process."""
    if marker is None:
        return
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    os.write(fd, f"killed worker {os.getpid()}\n".encode())
    os.close(fd)
    os._exit(1)


def _call(marker: str | None, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """The body of every task: the job's own function, then the fault hook (a worker that
    dies there has done the work and loses it, as a machine dying mid-task would)."""
    result = fn(*args, **kwargs)
    _die_once(marker)
    return result


def _unwrap(ray: ModuleType, error: Exception) -> Exception:
    """A task's TensegrityInputError as one (its message, without the remote traceback)."""
    cause = getattr(error, "cause", None)
    if isinstance(error, ray.exceptions.RayTaskError) and isinstance(cause, _Error):
        return _Error(*cause.args)
    return error


def run_tasks(
    fn: Callable[..., Any],
    calls: list[tuple[tuple[Any, ...], dict[str, Any]]],
    *,
    options: dict[str, Any] | None = None,
) -> Iterator[tuple[int, Any]]:
    """Runs ``fn(*args, **kwargs)`` for every ``(args, kwargs)`` of ``calls`` as Ray tasks
    (in a :func:`session`) and yields ``(call index, result)`` as they finish. A task
    whose worker dies is retried (:data:`MAX_RETRIES`); a task's TensegrityInputError is
    raised as itself; when the caller stops early (an error while writing), the tasks
    still running are cancelled. ``options`` are Ray's (``num_cpus``, ``num_gpus``).
    Pass large shared arguments as ``ray.put`` references: Ray resolves them in the task.

    Example:
        >>> with session(num_cpus=1):  # doctest: +SKIP
        ...     sorted(run_tasks(pow, [((2, 3), {}), ((3, 2), {})]))
        [(0, 8), (1, 9)]
    """
    ray = require_ray()
    marker = os.environ.get(FAULT_MARKER_ENV) or None
    task = ray.remote(_call).options(max_retries=MAX_RETRIES, **(options or {}))
    pending = {task.remote(marker, fn, *a, **kw): i for i, (a, kw) in enumerate(calls)}
    try:
        while pending:
            (done,), _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(done)
            try:
                result = ray.get(done)
            except Exception as e:
                raise _unwrap(ray, e) from None
            yield index, result
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


def map_shards(
    job: Callable[..., Any],
    source: Any,
    count: int,
    *,
    shards: int,
    cpus_per_task: int = 1,
    **kwargs: Any,
) -> Iterator[tuple[int, Any]]:
    """The ``shards`` shards of a dataset job as Ray tasks: ``job(source, count,
    shard="I/N", threads=cpus_per_task, progress=False, **kwargs)`` for every ``I``, with
    ``source`` (the structure of :func:`~tensegrity_rs.generate_pool`, the pool of
    :func:`~tensegrity_rs.label_openings`) put into the object store once. Yields
    ``(I, dataset)`` as shards finish, for :func:`tensegrity_rs.datasets.write_folder`.

    Example: see the module's.
    """
    from tensegrity_rs._checks import integer

    shards = integer(shards, "shards", 1)
    count = integer(count, "count", 1)
    if shards > count:
        raise _Error(f"shards: {shards} shards of a job of {count} would leave some empty")
    ray = require_ray()
    ref = ray.put(source)
    extra = dict(kwargs, threads=cpus_per_task, progress=False)
    calls = [((ref, count), dict(extra, shard=f"{i}/{shards}")) for i in range(shards)]
    yield from run_tasks(job, calls, options={"num_cpus": cpus_per_task})


def task_resources(device: str | None) -> tuple[dict[str, Any], str]:
    """Ray resources and the torch device of one training task: one GPU where the cluster
    has GPUs (and ``device`` is not ``cpu``), otherwise one CPU.

    Example:
        >>> with session(num_cpus=1):  # doctest: +SKIP
        ...     task_resources(None)
        ({'num_cpus': 1}, 'cpu')
    """
    ray = require_ray()
    gpus = ray.cluster_resources().get("GPU", 0)
    if device not in (None, "cpu") and not str(device).startswith("cuda"):
        raise _Error(f"--device: must be cpu or cuda[:N], got {device!r}")
    if device is not None and str(device).startswith("cuda") and not gpus:
        raise _Error(f"--device: {device!r} asked for, but the Ray cluster has no GPU")
    if gpus and device != "cpu":
        return {"num_cpus": 1, "num_gpus": 1}, "cuda"
    return {"num_cpus": 1}, "cpu"
