"""The ``adt`` application: command registration and the error-to-exit-code path.

Exit codes (docs/architecture.md): 0 success, 2 bad input or usage (one line, no traceback),
1 internal error. ``--debug`` shows the traceback.
"""

from __future__ import annotations

import sys
import traceback

import typer

from adt.cli import demo, evaluate, ingest, models, retrain, simulate, train, validate
from adt.errors import AdtError

app = typer.Typer(
    name="adt",
    help="Learn how an articulated dump truck slides, and prove the model in a gray-box MPC."
    "\n\nEvery command takes --json; add --debug anywhere to see a traceback on errors.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
for _command in (simulate, ingest, train, validate, models, evaluate, retrain, demo):
    _command.register(app)


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``adt`` console script."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    if debug:
        args.remove("--debug")
    try:
        code = app(args=args, prog_name="adt", standalone_mode=False)
    except typer.TyperException as exc:  # usage errors: bad option, bad value, no command
        if type(exc).__name__ == "NoArgsIsHelpError":
            sys.exit(2)
        print(f"error: {exc.format_message()} (see adt --help)", file=sys.stderr)
        sys.exit(getattr(exc, "exit_code", 2))
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        print("error: aborted", file=sys.stderr)
        sys.exit(1)
    except AdtError as exc:
        if debug:
            traceback.print_exc()
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:
        if debug:
            traceback.print_exc()
        else:
            print(f"internal error: {type(exc).__name__}: {exc} (run with --debug for the "
                  "traceback)", file=sys.stderr)
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
