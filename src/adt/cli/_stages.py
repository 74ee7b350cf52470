"""What a long command is doing: one timestamped line per stage on stderr.

The convention every command follows (``ingest``, ``train``, ``retrain``, ``evaluate``,
``demo``)::

    [    0.0 s] train: fitting 2400 points (exact GP)
    [   12.3 s] train: validating on 600 held-out rows

- the stamp is the wall time since the command started its work [s], one decimal, right
  aligned, so that a log reads down a column; then the command's name and the stage;
- on stderr (stdout carries only the result: the table, or ``--json``'s one object), one
  line per stage, never rewritten in place, the same on a terminal, in a pipe, a log or CI;
- silent under ``--quiet`` and ``--json`` (pass ``enabled=False``): those runs print their
  result, and warnings and errors one line each, nothing else.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rich.console import Console

from adt.cli._common import stderr


def stage_line(command: str, seconds: float, stage: str) -> str:
    """One stage line: ``[   12.3 s] command: stage`` (``seconds`` since the start [s])."""
    return f"[{seconds:7.1f} s] {command}: {stage}"


class Stages:
    """Prints :func:`stage_line` for each stage of ``command`` on stderr (see the module).

    Call it with each stage's description; it is also a context manager (a no-op, kept so
    that a command reads ``with Stages(...) as stages:``). ``clock`` gives seconds.

    >>> import io
    >>> from rich.console import Console
    >>> out = io.StringIO()
    >>> ticks = iter([100.0, 112.34])
    >>> say = Stages("demo", clock=lambda: next(ticks), console=Console(file=out))
    >>> say("training")
    >>> out.getvalue()
    '[   12.3 s] demo: training\\n'
    """

    def __init__(self, command: str, enabled: bool = True, *,
                 clock: Callable[[], float] = time.perf_counter,
                 console: Console | None = None) -> None:
        self.command = command
        self.enabled = enabled
        self._clock = clock
        self._console = console if console is not None else stderr
        self._t0 = clock()

    def __enter__(self) -> Stages:
        return self

    def __call__(self, stage: str) -> None:
        if not self.enabled:
            return
        line = stage_line(self.command, self._clock() - self._t0, stage)
        self._console.print(line, highlight=False, markup=False, soft_wrap=True)

    def __exit__(self, *exc: object) -> None:
        return None
