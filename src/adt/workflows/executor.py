"""The executor seam: one map of a plain function over serialisable items, run by a local
process pool (``local``, the default) or by Ray (``ray``: a cluster at ``--ray-address`` /
``$RAY_ADDRESS``, else a local Ray started for the run).

Both run the same wrapper (:func:`run_one`) around the same function, so a task's outcome is
the same on either: its value, or a :class:`TaskFailure` when it raised or its worker died.
A failure is that item's, never the whole map's; the caller decides what it means. The wrapper
also runs every task's numeric libraries on one thread (:func:`task_threads`), in this process,
in a pool worker and in a Ray worker alike, so their sums run in one order and a task's
numbers are the same bit for bit on either executor.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Generic, Literal, TypeVar

from adt.errors import ConfigError, one_line

T = TypeVar("T")
R = TypeVar("R")

ExecutorName = Literal["local", "ray"]
EXECUTORS: tuple[ExecutorName, ...] = ("local", "ray")
RAY_ADDRESS_ENV = "RAY_ADDRESS"
#: Threads of a task's numeric libraries (numpy's BLAS, OpenMP, torch) on every executor.
TASK_THREADS = 1
_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class TaskFailure:
    """Why one task gave no value: the exception it raised (``error``) or its worker's death."""

    reason: str
    error: BaseException | None = None


@dataclass(frozen=True)
class Outcome(Generic[R]):
    """One task's value, or its failure."""

    value: R | None
    failure: TaskFailure | None = None

    @property
    def ok(self) -> bool:
        """True when the task returned a value."""
        return self.failure is None


OnDone = Callable[[int, "Outcome[Any]"], None]


@contextmanager
def task_threads(n: int = TASK_THREADS) -> Iterator[None]:
    """Run numpy's BLAS, OpenMP and torch on ``n`` threads inside the block, then restore them.

    A BLAS product or a torch reduction split over another number of threads adds in
    another order: without this, a site retrained here and in a Ray worker (which Ray starts
    with ``OMP_NUM_THREADS=1``) differed in the last digits of ``kernel.npz``'s ``var_neg``
    and of the std calibration (``tests/workflows/test_ray_executor.py`` fails; decision
    0007). Libraries already loaded are limited (threadpoolctl, torch's own setting); the
    environment variables cover those that a task loads first (torch imported inside the
    task initialises on ``n`` threads and keeps them in this process).
    """
    from threadpoolctl import threadpool_limits

    saved = {k: os.environ.get(k) for k in _THREAD_ENV}
    os.environ.update({k: str(n) for k in _THREAD_ENV})
    torch = sys.modules.get("torch")
    torch_before = torch.get_num_threads() if torch is not None else None
    try:
        with threadpool_limits(limits=n):
            if torch is not None:
                torch.set_num_threads(n)
            yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if torch is not None and torch_before is not None:
            torch.set_num_threads(torch_before)


def run_one(fn: Callable[[T], R], item: T) -> Outcome[R]:
    """Call ``fn(item)`` on :data:`TASK_THREADS` threads (:func:`task_threads`); an exception
    becomes the outcome's failure (what workers run)."""
    try:
        with task_threads():
            return Outcome(fn(item))
    except Exception as exc:
        return Outcome(None, TaskFailure(one_line(exc), exc))


class Executor(ABC):
    """Runs ``fn`` over items; :meth:`map` returns outcomes in input order."""

    name: ExecutorName
    workers: int

    @abstractmethod
    def map(self, fn: Callable[[T], R], items: Sequence[T],
            on_done: OnDone | None = None) -> list[Outcome[R]]:
        """Outcomes of ``fn`` on each item, in input order; ``on_done(index, outcome)`` as
        each finishes (in completion order)."""

    def close(self) -> None:  # noqa: B027 - most executors hold nothing
        """Release what the executor started."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


StartMethod = Literal["forkserver", "spawn", "fork"]


def _default_sigterm() -> None:
    """A pool worker dies on SIGTERM: when a worker dies the pool terminates the others, and
    a handler a forked worker inherited (Ray's driver, ``adt``'s own) would keep one alive,
    blocked, and the pool waiting for it forever."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


class LocalExecutor(Executor):
    """``jobs`` 1: in this process, one item after another; more: a process pool. A worker
    that dies fails the items it may have held; the rest run on in a fresh pool.

    The pool's workers start from a fork server (``start_method``) rather than by forking
    this process: a process that has run torch on several threads holds an OpenMP thread
    team that a forked child waits on forever (seen: ``gomp_team_barrier_wait_end`` in both
    workers after a fit in the parent). ``"fork"`` is there for tests that patch this
    process and want the workers to inherit the patch.
    """

    name: ExecutorName = "local"

    def __init__(self, jobs: int = 1, *, start_method: StartMethod = "forkserver") -> None:
        if jobs < 1:
            raise ConfigError(f"--jobs must be at least 1, got {jobs}")
        self.workers = jobs
        self.start_method = start_method

    def map(self, fn: Callable[[T], R], items: Sequence[T],
            on_done: OnDone | None = None) -> list[Outcome[R]]:
        """See :meth:`Executor.map`."""
        out: dict[int, Outcome[R]] = {}

        def done(i: int, o: Outcome[R]) -> None:
            out[i] = o
            if on_done:
                on_done(i, o)

        if self.workers == 1 or len(items) <= 1:
            for i, item in enumerate(items):
                done(i, run_one(fn, item))
            return [out[i] for i in range(len(items))]
        pending = list(range(len(items)))
        width = min(self.workers, len(items), os.cpu_count() or 1)
        workers = width
        while pending:
            pending, culprit = self._pool_round(fn, items, pending, workers, done,
                                                self.start_method)
            # a worker died: one item per pool until the culprit is known, then wide again
            workers = width if culprit or not pending else 1
        return [out[i] for i in range(len(items))]

    @staticmethod
    def _pool_round(fn: Callable[[T], R], items: Sequence[T], pending: list[int],
                    workers: int, done: Callable[[int, Outcome[R]], None],
                    start_method: StartMethod) -> tuple[list[int], bool]:
        """Run ``pending`` in one pool; returns the indices left when a worker died and
        whether the culprit was found (in a pool of one worker: the first item it broke)."""
        context = multiprocessing.get_context(start_method)
        with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                 initializer=_default_sigterm) as pool:
            futures: dict[Future[Outcome[R]], int] = {
                pool.submit(run_one, fn, items[i]): i for i in pending}
            order = list(futures) if workers == 1 else as_completed(futures)
            left: list[int] = []
            culprit = False
            for fut in order:
                i = futures[fut]
                try:
                    done(i, fut.result())
                except BrokenProcessPool as exc:
                    if workers == 1 and not culprit:
                        culprit = True
                        done(i, Outcome(None, TaskFailure(f"worker died ({one_line(exc)})")))
                    else:
                        left.append(i)
                except Exception as exc:  # the result could not be sent back (pickling)
                    done(i, Outcome(None, TaskFailure(one_line(exc), exc)))
        return sorted(left), culprit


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

