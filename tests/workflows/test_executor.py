"""The local executor: outcomes in input order, a raising task or a dying worker fails only
its item (ingest's dying worker: tests/pipeline/test_ingest_executor.py); bad executor input."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from adt.errors import ConfigError
from adt.parallel import LocalExecutor
from adt.workflows.executor import make_executor


def _square_or_fail(x: int) -> int:
    if x == 3:
        raise ValueError("three is refused")
    if x == 5:
        os._exit(1)  # the worker dies
    return x * x


@pytest.mark.parametrize("jobs", [1, 2])
def test_outcomes_in_order_and_failures_are_the_items_own(jobs: int) -> None:
    items = [0, 1, 2, 3, 4] if jobs == 1 else [0, 1, 2, 3, 4, 5, 6, 7]
    seen: list[int] = []
    # fork: a fork server's workers cannot import this test module (not on sys.path)
    ex = LocalExecutor(jobs, start_method="fork")
    outs = ex.map(_square_or_fail, items, on_done=lambda i, o: seen.append(i))
    assert sorted(seen) == list(range(len(items)))
    assert [o.value for o in outs if o.ok] == [x * x for x in items if x not in (3, 5)]
    assert outs[3].failure is not None and outs[3].failure.reason == (
        "ValueError: three is refused")
    assert isinstance(outs[3].failure.error, ValueError)
    if jobs == 2:
        assert outs[5].failure is not None and "worker died" in outs[5].failure.reason


def test_bad_executor_input_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="unknown executor 'dask'"):
        make_executor("dask")
    with pytest.raises(ConfigError, match="--ray-address goes with --executor ray"):
        make_executor("local", ray_address="ray://head:10001")
    with pytest.raises(ConfigError, match="at least 1"):
        make_executor("local", jobs=0)


def _die_or_wait(item: tuple[str, str]) -> str:
    what, flag = item
    if what == "die":
        deadline = time.monotonic() + 20.0
        while not os.path.exists(flag) and time.monotonic() < deadline:
            time.sleep(0.01)  # until the other worker is asleep
        os._exit(1)
    if not os.path.exists(flag):  # the first time: asleep when the pool breaks
        Path(flag).touch()
        time.sleep(60)
    return what


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="the pool needs two workers at once")
def test_a_dying_worker_does_not_leave_the_pool_waiting_on_another(tmp_path: Path) -> None:
    """The pool terminates the other workers when one dies; a SIGTERM handler they inherited
    (as Ray's driver installs one) must not keep them alive: the map ends in seconds."""
    old = signal.signal(signal.SIGTERM, lambda *_: None)  # inherited by the forked workers
    try:
        t0 = time.monotonic()
        flag = str(tmp_path / "slept")
        outs = LocalExecutor(2, start_method="fork").map(
            _die_or_wait, [("die", flag), ("wait", flag)])
    finally:
        signal.signal(signal.SIGTERM, old)
    assert time.monotonic() - t0 < 30.0
    assert outs[0].failure is not None and "worker died" in outs[0].failure.reason
    assert outs[1].value == "wait"  # run again in a fresh pool
