"""The one way tests drive the ``adt`` command line: :func:`run` gives exit code, stdout and
stderr of a command (:func:`run_json`: its one JSON object).

In-process by default: ``adt.cli.main.main(argv)`` with ``sys.stdout``/``sys.stderr``
captured and the environment and working folder set for the call (restored afterwards), the
same code path as the console script less the interpreter start. ``process=True`` runs a real
``adt`` process instead (the console script's entry, ``adt.cli._entry:main``, in a fresh
interpreter), only where the process itself is what a test checks:

- signals (Ctrl-C, SIGTERM, a server killed with SIGKILL): :func:`start`, the same process
  not waited for;
- what belongs to a process: a closed stdout, a resource limit (``preexec_fn``), the exit of
  the console script while other threads still print;
- blocked imports: ``prelude`` (an import hook run before the CLI, say one that refuses
  torch) needs a fresh interpreter;
- on a terminal: rich reads ``TTY_INTERACTIVE`` when its consoles are made.

Installs are the one place that does not come here: tests/test_truck_install.py runs the
``adt`` script of a venv of its own, which is what it tests.

Every run sees ``$ADT_REGISTRY`` unset (a registry of the caller's shell must not leak in) and
``$ADT_HOME`` set to ``home`` when given.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Python run before the CLI in a real process: the console script's entry point.
ENTRY = "from adt.cli._entry import main; main()"


@dataclass(frozen=True)
class Result:
    """One finished command: its exit code, and what it wrote on stdout and stderr."""

    args: tuple[str, ...]
    code: int
    stdout: str
    stderr: str

    def __iter__(self) -> Iterator[Any]:
        """``code, out, err = run(...)``."""
        return iter((self.code, self.stdout, self.stderr))

    def json(self) -> Any:
        """stdout as the one JSON object it must be (nothing else printed there)."""
        return json.loads(self.stdout)


def environment(home: Path | None = None,
                env: Mapping[str, str | None] | None = None) -> dict[str, str]:
    """The environment a command runs with: this one, ``$ADT_REGISTRY`` removed, ``$ADT_HOME``
    = ``home`` (if given), then ``env`` (a value None removes that variable)."""
    out = dict(os.environ)
    out.pop("ADT_REGISTRY", None)
    if home is not None:
        out["ADT_HOME"] = str(home)
    for key, value in (env or {}).items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = value
    return out


def command(*args: str, prelude: str = "") -> list[str]:
    """The argv of a real ``adt`` process running ``args``; ``prelude`` is Python run in that
    interpreter before the CLI starts (an import hook, say)."""
    code = f"{prelude}\nimport sys\nsys.argv = ['adt', *sys.argv[1:]]\n{ENTRY}" if prelude \
        else ENTRY
    return [sys.executable, "-c", code, *args]


def run(*args: str, home: Path | None = None, env: Mapping[str, str | None] | None = None,
        cwd: Path | None = None, expect: int | None = None, process: bool = False,
        prelude: str = "", timeout: float = 600.0, **popen: Any) -> Result:
    """Run ``adt args``; with ``expect``, assert that it exits so (stderr in the message).

    In-process unless ``process`` (or ``prelude``, or Popen keywords such as ``preexec_fn``,
    which only a process has); ``timeout`` [s] bounds a process only."""
    if process or prelude or popen:
        proc = subprocess.run(command(*args, prelude=prelude), capture_output=True, text=True,
                              env=environment(home, env), cwd=cwd, timeout=timeout, **popen)
        result = Result(tuple(args), proc.returncode, proc.stdout, proc.stderr)
    else:
        result = _in_process(list(args), environment(home, env), cwd)
    if expect is not None:
        assert result.code == expect, (args, result.code, result.stderr[-2000:])
    return result


def run_json(*args: str, home: Path | None = None, expect: int = 0, **kw: Any) -> Any:
    """``run(*args, "--json")`` that must exit ``expect``: its stdout's one JSON object."""
    return run(*args, "--json", home=home, expect=expect, **kw).json()


def start(*args: str, home: Path | None = None, env: Mapping[str, str | None] | None = None,
          **popen: Any) -> subprocess.Popen[str]:
    """A real ``adt args`` process, not waited for (stdout and stderr piped, text)."""
    popen.setdefault("stdout", subprocess.PIPE)
    popen.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen(command(*args), text=True, env=environment(home, env), **popen)


def copy_home(home: Path, to: Path) -> Path:
    """A copy of the workspace ``home`` at ``to`` (datasets, registry, runs): a test that
    writes to a shared workspace works on its own copy."""
    shutil.copytree(home, to, symlinks=True)
    return to


def _in_process(argv: list[str], env: dict[str, str], cwd: Path | None) -> Result:
    from adt.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    code: int
    with _environ(env), contextlib.chdir(cwd or os.getcwd()), \
            contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(argv)
        except SystemExit as done:
            code = _exit_code(done.code, err)
        else:
            code = 0
    return Result(tuple(argv), code, out.getvalue(), err.getvalue())


def _exit_code(code: object, err: io.StringIO) -> int:
    """SystemExit's code as the process would exit with it (None 0, a message 1)."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=err)
    return 1


@contextlib.contextmanager
def _environ(env: dict[str, str]) -> Iterator[None]:
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)
