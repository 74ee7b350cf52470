"""The ``adt`` console script: the command line if its extra is installed, else one line.

The base distribution (``pip install adt-graybox``) is the truck side and needs numpy only;
the command line needs the ``cli`` extra. This module imports nothing but the standard
library until the command line is there, so that a numpy-only install prints what to install
(exit 2) instead of a traceback. Errors from adt's own modules are never hidden.
"""

from __future__ import annotations

import sys

#: The install command printed when the command line's dependencies are missing.
INSTALL_HINT = "pip install 'adt-graybox[cli]'"


def main() -> None:
    """Run ``adt.cli.main.main``; exit 2 with one line if a dependency of it is missing."""
    try:
        from adt.cli.main import main as cli_main
    except ModuleNotFoundError as exc:
        missing = (exc.name or "").split(".")[0]
        if not missing or missing == "adt":
            raise  # a module of adt itself is missing: a broken install, show it
        print(f"adt: the command line needs the cli extra (module {missing!r} is not "
              f"installed): {INSTALL_HINT}", file=sys.stderr)
        raise SystemExit(2) from None
    cli_main()
