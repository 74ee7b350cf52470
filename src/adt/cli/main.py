"""The ``adt`` application: command registration and the error-to-exit-code path.

Exit codes (docs/architecture.md): 0 success, 2 bad input or usage (one line, no traceback),
1 internal error, 130 interrupted (SIGINT, Ctrl-C), 143 terminated (SIGTERM). ``--debug``
shows the traceback. SIGTERM is raised in the program as :class:`Terminated` (a
``KeyboardInterrupt``), so it unwinds like Ctrl-C: temporary files are removed, nothing half
written stays. Once the command has finished, both signals are ignored while the process
exits, so a stop that comes after the result was printed cannot turn exit 0 into a kill.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import sqlite3
import sys
import textwrap
import traceback
from typing import Annotated, Any, NoReturn

import typer

import adt
from adt.cli import (
    datasets,
    demo,
    evaluate,
    fleet,
    ingest,
    models,
    registry_ops,
    retrain,
    rollouts,
    serve,
    service,
    simulate,
    sweep,
    train,
    validate,
)
from adt.cli._common import JSON_STREAMS
from adt.errors import AdtError

app = typer.Typer(
    name="adt",
    help="Learn how an articulated dump truck slides, and prove the model in a gray-box MPC."
    "\n\nEvery command takes --json; add --debug anywhere to see a traceback on errors.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # plain help: no type tag on every flag, "[m]" stays text
)


def _version(value: bool) -> None:
    if value:
        print(f"adt {adt.__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="print the version and exit")] = False,
) -> None:
    """Learn how an articulated dump truck slides, and prove the model in a gray-box MPC."""


for _command in (simulate, ingest, train, validate, models, registry_ops, datasets, evaluate,
                 retrain, demo, serve, service, sweep, rollouts, fleet):
    _command.register(app)


def _tidy_help(text: str) -> str:
    """A command's help as click should get it: the prose of each paragraph on unindented
    lines (click rewraps it), the example lines after ``Example:`` as a verbatim block."""
    prose, sep, example = text.partition("Example:")
    paragraphs = [" ".join(line.strip() for line in par.splitlines() if line.strip())
                  for par in prose.split("\n\n")]
    out = "\n\n".join(p for p in paragraphs if p)
    if sep:
        lines = [line.rstrip() for line in example.strip("\n").splitlines()]
        if len(lines) == 1 and lines[0].strip():  # "Example: adt ..." on one line
            return f"{out}\n\nExample: {lines[0].strip()}"
        body = "\n".join(lines)
        out += "\n\nExample:\n\n\b\n" + textwrap.indent(textwrap.dedent(body), "  ")
    return out


def _tidy_all_help(typer_app: typer.Typer) -> None:
    for info in typer_app.registered_commands:
        if info.help:
            info.help = _tidy_help(info.help)
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            _tidy_all_help(group.typer_instance)


_tidy_all_help(app)


_INTERRUPTED = 130
_TERMINATED = 143  # 128 + SIGTERM, as a shell reports a process SIGTERM ended

_EXTRA_OF = {  # a dependency a command imports when it runs -> the extra that installs it
    "torch": "train", "fastapi": "serve", "uvicorn": "serve", "fastapi_offline": "serve",
    "ray": "ray", "mlflow": "mlflow", "sqlalchemy": "mlflow", "alembic": "mlflow",
    "pandas": "mlflow",
}


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that it unwinds as Ctrl-C does."""


_terminated = [False]  # set once SIGTERM came (typer may hand back only "130")


def _on_sigterm(signum: int, frame: object) -> None:
    _terminated[0] = True
    raise Terminated()


_as_script = [False]  # main() runs as the console script (argv None), not as a function


def _install_stop_handlers() -> Any:
    """SIGTERM as :class:`Terminated`; SIGINT stays Python's KeyboardInterrupt. Returns the
    SIGTERM handler it replaced (None when not on the main thread)."""
    with contextlib.suppress(ValueError):  # not the main thread (main() called in a thread)
        return signal.signal(signal.SIGTERM, _on_sigterm)
    return None


def _exit(code: int) -> NoReturn:
    """Exit with ``code``. As the console script, SIGINT and SIGTERM are ignored from here
    on: the result is out (or the error line printed), and a stop during interpreter
    shutdown must not end the process by the signal instead of this code. Called as a
    function, the caller's signal handling is left alone."""
    if _as_script[0]:
        with contextlib.suppress(ValueError):
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
    sys.exit(code)


def _stopped(exc: BaseException | None) -> tuple[str, int] | None:
    """("interrupted", 130) or ("terminated", 143) when ``exc`` is a stop, else None."""
    if isinstance(exc, Terminated) or (_terminated[0] and isinstance(exc, KeyboardInterrupt)):
        return "terminated", _TERMINATED
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", _INTERRUPTED
    return None
_FILE_SYSTEM_REFUSALS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES,
                         errno.EPERM, errno.ENAMETOOLONG}


def _check_stdout() -> None:
    """Refuse to start with stdout closed: a command would do its work (register a model,
    say) and then fail to report it, so a retry would duplicate the work."""
    try:
        os.fstat(1)
    except OSError:
        raise AdtError("stdout is closed; give the command somewhere to write") from None
    if sys.stdout is None or sys.stdout.closed:
        raise AdtError("stdout is closed; give the command somewhere to write")


_REPEATED = {"--data", "--validate-on"}  # list options that also take "--data A B"


def _expand_repeated(args: list[str]) -> list[str]:
    """``--data A B`` as ``--data A --data B`` (typer wants the flag before each value)."""
    out: list[str] = []
    flag: str | None = None
    for arg in args:
        if arg in _REPEATED:
            flag = arg
            continue
        if flag is not None and not arg.startswith("-"):
            out += [flag, arg]
            continue
        if flag is not None and out[-2:-1] != [flag]:
            out.append(flag)  # a flag with no value: let typer say so
        flag = None
        out.append(arg)
    if flag is not None and out[-2:-1] != [flag]:
        out.append(flag)
    return out


def _fail(message: str, code: int, json_mode: bool, details: dict[str, object] | None = None
          ) -> NoReturn:
    """``error: message`` on stderr; under ``--json`` also a JSON error object on stdout."""
    print(f"error: {message}", file=sys.stderr)
    if json_mode:
        out = JSON_STREAMS[-1] if JSON_STREAMS else sys.stdout
        with contextlib.suppress(OSError):  # stdout went away: the stderr line stands
            print(json.dumps({"error": message, "exit_code": code, **(details or {})},
                             default=str), file=out, flush=True)
    _exit(code)


def _disk_full(exc: sqlite3.OperationalError) -> bool:
    """Whether SQLite failed because the disk is full or refused the write."""
    text = str(exc).lower()
    return "disk is full" in text or "disk i/o error" in text or "readonly" in text


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``adt`` console script (``argv`` None), or the CLI called as a
    function with ``argv``: then the caller's SIGTERM handler is restored afterwards."""
    _as_script[0] = argv is None
    previous_sigterm = _install_stop_handlers()
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    if debug:
        args.remove("--debug")
    json_mode = "--json" in args
    args = _expand_repeated(args)
    if json_mode:  # stdout holds the one JSON object: anything else printed goes to stderr
        with contextlib.suppress(OSError, AdtError):
            _check_stdout()  # (a closed stdout is refused below, with the usual line)
            JSON_STREAMS.append(sys.stdout)
            sys.stdout = sys.stderr
    try:
        _run(args, debug, json_mode)
    finally:
        # called as a function (tests, a caller in-process): its stdout back. As the console
        # script (argv None) stdout stays on stderr while the process exits, so that Ray's
        # shutdown lines do not follow the JSON either.
        if json_mode and JSON_STREAMS and argv is not None:
            sys.stdout = JSON_STREAMS.pop()
        if argv is not None and previous_sigterm is not None:
            signal.signal(signal.SIGTERM, previous_sigterm)
            _terminated[0] = False


def _run(args: list[str], debug: bool, json_mode: bool) -> NoReturn:
    """Run the command ``args``; every way out is an exit with the documented code."""
    try:
        if not JSON_STREAMS:
            _check_stdout()
        code = app(args=args, prog_name="adt", standalone_mode=False)
    except typer.TyperException as exc:  # usage errors: bad option, bad value, no command
        if type(exc).__name__ == "NoArgsIsHelpError":
            _exit(2)
        _fail(f"{exc.format_message()} (see adt --help)", getattr(exc, "exit_code", 2),
              json_mode)
    except typer.Exit as exc:
        _exit(exc.exit_code)
    except typer.Abort as exc:  # click turns Ctrl-C (and our SIGTERM) into Abort
        stop = _stopped(exc.__cause__ or exc.__context__)
        _fail(*(stop or ("aborted", 1)), json_mode)
    except AdtError as exc:
        if debug:
            traceback.print_exc()
        _fail(str(exc), 2, json_mode, exc.details)
    except OSError as exc:
        if debug or (exc.filename is None and exc.errno not in _FILE_SYSTEM_REFUSALS):
            raise  # not about a file: a bug of ours
        # the file system refused (disk full, name too long, no permission): not a bug
        where = ("writing the output" if exc.filename is None else exc.filename
                 if exc.filename2 is None else f"{exc.filename} -> {exc.filename2}")
        _fail(f"{where}: {exc.strerror or exc}", 2, json_mode)
    except sqlite3.OperationalError as exc:
        if debug or not _disk_full(exc):
            raise
        _fail(f"SQLite database: {exc} (disk full or not writable)", 2, json_mode)
    except KeyboardInterrupt as exc:
        _fail(*(_stopped(exc) or ("interrupted", _INTERRUPTED)), json_mode)
    except Exception as exc:
        missing = (exc.name or "") if isinstance(exc, ModuleNotFoundError) else ""
        extra = _EXTRA_OF.get(missing.split(".")[0])
        if extra is not None and not debug:  # an extra not installed: how to install it
            _fail(f"this command needs the {extra} extra (module '{missing}' is not "
                  f"installed): pip install 'adt-graybox[{extra}]'", 2, json_mode)
        if debug:
            traceback.print_exc()
        else:
            print(f"internal error: {type(exc).__name__}: {exc} (run with --debug for the "
                  "traceback)", file=sys.stderr)
        _exit(1)
    if code == _INTERRUPTED:  # typer returns Ctrl-C (and our SIGTERM) as exit code 130
        message, status = ("terminated", _TERMINATED) if _terminated[0] else (
            "interrupted", _INTERRUPTED)
        _fail(message, status, json_mode)
    _exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
