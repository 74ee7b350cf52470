"""The executor seam: one map of a plain function over serialisable items, run by a local
process pool (``local``, the default: :class:`adt.parallel.LocalExecutor`) or by Ray
(``ray``: a cluster at ``--ray-address`` / ``$RAY_ADDRESS``, else a local Ray started for the
run).

Both run the same wrapper (:func:`adt.parallel.run_one`) around the same function, so a
task's outcome is the same on either: its value, or a :class:`TaskFailure` when it raised or
its worker died (see :mod:`adt.parallel`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from adt.errors import ConfigError
from adt.parallel import (
    TASK_THREADS,
    Executor,
    ExecutorName,
    LocalExecutor,
    OnDone,
    Outcome,
    StartMethod,
    TaskFailure,
    one_line,
    run_one,
    task_threads,
)

__all__ = [
    "EXECUTORS", "RAY_ADDRESS_ENV", "TASK_THREADS", "Executor", "ExecutorName",
    "LocalExecutor", "OnDone", "Outcome", "RayExecutor", "StartMethod", "TaskFailure",
    "check_ray_address", "executor_for", "make_executor", "one_line", "run_one",
    "task_threads",
]

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS: tuple[ExecutorName, ...] = ("local", "ray")
RAY_ADDRESS_ENV = "RAY_ADDRESS"

#: How long :func:`check_ray_address` waits for a Ray head to accept a connection [s].
RAY_CONNECT_TIMEOUT_S = 15.0
_RAY_DEFAULT_PORTS = {"ray": 10001, "": 6379}  # Ray Client (ray://), the GCS


def check_ray_address(address: str, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """Refuse a Ray address where nothing accepts a TCP connection within ``timeout_s`` [s]
    (``ray.init`` would retry for minutes): ``host:port``, ``ray://host:port`` or a bare
    host (ports 6379 and 10001); ``auto`` and ``local`` are Ray's to resolve."""
    import socket
    from urllib.parse import urlsplit

    if address in ("auto", "local"):
        return
    scheme = address.split("://", 1)[0] if "://" in address else ""
    try:
        parts = urlsplit(address if scheme else f"//{address}")
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise ConfigError(f"Ray address {address!r}: not host:port ({exc})") from None
    if not host:
        raise ConfigError(f"Ray address {address!r}: not host:port")
    port = port or _RAY_DEFAULT_PORTS.get(scheme, 6379)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        why = (f"nothing answered at {host}:{port} within {timeout_s:g} s"
               if isinstance(exc, TimeoutError)
               else f"{(exc.strerror or type(exc).__name__).lower()} at {host}:{port}")
        raise ConfigError(f"cannot reach the Ray cluster at {address}: {why}") from None


class RayExecutor(Executor):
    """Ray tasks, at most ``jobs`` in flight (default: the cluster's CPUs). Connects to
    ``address`` (or ``$RAY_ADDRESS``), or to the Ray this process has already started, else
    starts a local Ray with ``jobs`` CPUs for the run and shuts it down on :meth:`close`."""

    name: ExecutorName = "ray"

    def __init__(self, jobs: int | None = None, address: str | None = None) -> None:
        try:
            import ray
        except ImportError as exc:  # pragma: no cover - make install has the ray extra
            raise ConfigError("--executor ray needs the ray extra: "
                              "pip install 'adt-graybox[ray]'") from exc
        if jobs is not None and jobs < 1:
            raise ConfigError(f"--jobs must be at least 1, got {jobs}")
        address = address or os.environ.get(RAY_ADDRESS_ENV) or None
        if address:
            check_ray_address(address)
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "logging_level": logging.WARNING,
                                      "configure_logging": True}
            env = {k: v for k in ("ADT_REGISTRY_TOKEN",) if (v := os.environ.get(k))}
            if env:  # workers on other machines open the served registry with it
                kwargs["runtime_env"] = {"env_vars": env}
            try:
                if address:
                    ray.init(address=address, **kwargs)
                else:
                    ray.init(address="local", num_cpus=jobs or os.cpu_count() or 1, **kwargs)
            except ConnectionError as exc:
                raise ConfigError(f"cannot reach the Ray cluster at {address}: "
                                  f"{one_line(exc)}") from exc
            except ValueError as exc:
                raise ConfigError(f"Ray: {one_line(exc)}") from exc
            self._started = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = max(1, min(jobs, cpus) if jobs else cpus)
        self._remote: Any = ray.remote(run_one).options(max_retries=0, num_cpus=1)

    def map(self, fn: Callable[[T], R], items: Sequence[T],
            on_done: OnDone | None = None) -> list[Outcome[R]]:
        """See :meth:`Executor.map`."""
        import ray
        from ray.exceptions import RayError, RayTaskError

        out: dict[int, Outcome[R]] = {}
        fn_ref = ray.put(fn)
        queue = list(range(len(items)))
        running: dict[Any, int] = {}
        while queue or running:
            while queue and len(running) < self.workers:
                i = queue.pop(0)
                running[self._remote.remote(fn_ref, items[i])] = i
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                i = running.pop(ref)
                try:
                    o: Outcome[R] = ray.get(ref)
                except RayTaskError as exc:  # run_one itself failed: a deserialisation error
                    o = Outcome(None, TaskFailure(one_line(exc.cause), exc.cause))
                except RayError as exc:  # the worker died (killed, out of memory, node lost)
                    o = Outcome(None, TaskFailure(f"worker died ({type(exc).__name__})"))
                out[i] = o
                if on_done:
                    on_done(i, o)
        return [out[i] for i in range(len(items))]

    def close(self) -> None:
        """Shut down the local Ray this executor started (a cluster is left as it is)."""
        if self._started:
            import ray

            ray.shutdown()
            self._started = False


def make_executor(name: str = "local", *, jobs: int | None = None,
                  ray_address: str | None = None) -> Executor:
    """The executor ``name`` (``local`` | ``ray``); a Ray address only goes with ``ray``."""
    if name not in EXECUTORS:
        raise ConfigError(f"unknown executor '{name}': use local or ray")
    if name == "local":
        if ray_address:
            raise ConfigError("--ray-address goes with --executor ray")
        return LocalExecutor(1 if jobs is None else jobs)
    return RayExecutor(jobs, ray_address)


@contextmanager
def executor_for(name: str = "local", *, jobs: int | None = None,
                 ray_address: str | None = None) -> Iterator[Executor]:
    """:func:`make_executor` as a context: closed (a local Ray shut down) on exit."""
    ex = make_executor(name, jobs=jobs, ray_address=ray_address)
    try:
        yield ex
    finally:
        ex.close()

