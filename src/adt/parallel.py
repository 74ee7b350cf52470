"""The local process pool: one map of a plain function over serialisable items, each
item's outcome its value or its failure (it raised, or its worker died), every task's numeric
libraries on one thread.

:class:`Executor` is the seam: :class:`LocalExecutor` here (this process, or a process pool),
and Ray's in :mod:`adt.workflows.executor`. Both run the same wrapper (:func:`run_one`) around
the same function, so a task's outcome is the same on either. A failure is that item's, never
the whole map's; the caller decides what it means. The wrapper also runs every task's numeric
libraries on one thread (:func:`task_threads`), in this process, in a pool worker and in a
Ray worker alike, so their sums run in one order and a task's numbers are the same bit for bit
on either executor.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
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

#: The executors' names: ``local`` here, ``ray`` in :mod:`adt.workflows.executor`.
ExecutorName = Literal["local", "ray"]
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

    def submit(self, fn: Callable[[T], R], item: T) -> Future[Outcome[R]]:
        """One task without waiting for it: its outcome as a future (never an exception).
        This default runs :meth:`map` of the one item on a thread of its own; a long-lived
        caller such as the training service submits as work arrives."""
        fut: Future[Outcome[R]] = Future()
        fut.set_running_or_notify_cancel()

        def work() -> None:
            try:
                fut.set_result(self.map(fn, [item])[0])
            except BaseException as exc:  # the executor itself failed: this task's failure
                fut.set_result(Outcome(None, TaskFailure(one_line(exc), exc)))

        threading.Thread(target=work, name="adt-submit", daemon=True).start()
        return fut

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
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def submit(self, fn: Callable[[T], R], item: T) -> Future[Outcome[R]]:
        """One task in a long-lived pool of ``jobs`` worker processes (started on first use,
        ended by :meth:`close`), so a caller that submits as work arrives keeps its own
        process free; a worker's death fails the tasks it may have held and the pool is
        started afresh for the next."""
        with self._lock:
            if self._pool is None:
                context = multiprocessing.get_context(self.start_method)
                self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=context,
                                                 initializer=_default_sigterm)
            pool = self._pool
        out: Future[Outcome[R]] = Future()
        out.set_running_or_notify_cancel()

        def settle(fut: Future[Outcome[R]]) -> None:
            try:
                out.set_result(fut.result())
            except BrokenProcessPool as exc:
                with self._lock:
                    if self._pool is pool:
                        self._pool = None
                pool.shutdown(wait=False, cancel_futures=True)
                out.set_result(Outcome(None, TaskFailure(f"worker died ({one_line(exc)})")))
            except Exception as exc:  # the result could not be sent back (pickling)
                out.set_result(Outcome(None, TaskFailure(one_line(exc), exc)))

        try:
            pool.submit(run_one, fn, item).add_done_callback(settle)
        except BrokenProcessPool as exc:  # broken between the check and the submit
            with self._lock:
                self._pool = None
            out.set_result(Outcome(None, TaskFailure(f"worker died ({one_line(exc)})")))
        return out

    def close(self) -> None:
        """End the pool of :meth:`submit`, if one was started (its tasks are finished first)."""
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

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
