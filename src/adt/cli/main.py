"""The ``adt`` application: command registration and the error-to-exit-code path.

Exit codes (docs/architecture.md): 0 success, 2 bad input or usage (one line, no traceback),
1 internal error. ``--debug`` shows the traceback.
"""

from __future__ import annotations

import errno
import os
import sys
import traceback

import typer

from adt.cli import (
    datasets,
    demo,
    evaluate,
    ingest,
    models,
    retrain,
    simulate,
    train,
    validate,
)
from adt.errors import AdtError

app = typer.Typer(
    name="adt",
    help="Learn how an articulated dump truck slides, and prove the model in a gray-box MPC."
    "\n\nEvery command takes --json; add --debug anywhere to see a traceback on errors.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
for _command in (simulate, ingest, train, validate, models, datasets, evaluate, retrain, demo):
    _command.register(app)


_INTERRUPTED = 130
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


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``adt`` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    if debug:
        args.remove("--debug")
    try:
        _check_stdout()
        code = app(args=args, prog_name="adt", standalone_mode=False)
    except typer.TyperException as exc:  # usage errors: bad option, bad value, no command
        if type(exc).__name__ == "NoArgsIsHelpError":
            sys.exit(2)
        print(f"error: {exc.format_message()} (see adt --help)", file=sys.stderr)
        sys.exit(getattr(exc, "exit_code", 2))
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort as exc:  # click turns Ctrl-C into Abort
        interrupted = isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt)
        print("error: interrupted" if interrupted else "error: aborted", file=sys.stderr)
        sys.exit(_INTERRUPTED if interrupted else 1)
    except AdtError as exc:
        if debug:
            traceback.print_exc()
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except OSError as exc:
        if debug or (exc.filename is None and exc.errno not in _FILE_SYSTEM_REFUSALS):
            raise  # not about a file: a bug of ours
        # the file system refused (disk full, name too long, no permission): not a bug
        where = ("writing the output" if exc.filename is None else exc.filename
                 if exc.filename2 is None else f"{exc.filename} -> {exc.filename2}")
        print(f"error: {where}: {exc.strerror or exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        sys.exit(_INTERRUPTED)
    except Exception as exc:
        if debug:
            traceback.print_exc()
        else:
            print(f"internal error: {type(exc).__name__}: {exc} (run with --debug for the "
                  "traceback)", file=sys.stderr)
        sys.exit(1)
    if code == _INTERRUPTED:  # typer returns Ctrl-C as exit code 130
        print("error: interrupted", file=sys.stderr)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
