"""The readers alone, best of N in one process: MCAP (``read_mcap``) and BLF
(``read_can_file``), for before/after comparisons of a reader change on a loaded machine.

    python benchmarks/readers.py REC.mcap REC.blf [--repeat 7]

(``benchmarks/ingest.py --workdir W`` leaves such a pair in W.) Run the old code with
``PYTHONPATH=<old checkout>/src`` in the same shell, alternating, and compare the minima.
"""

from __future__ import annotations

import argparse
import time

from adt.pipeline.can import read_can_file
from adt.pipeline.mcap.reader import read_mcap
from adt.pipeline.site import load_site


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mcap")
    ap.add_argument("blf")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    site = load_site()
    read_mcap(args.mcap, site)  # warm: numba's cache, imports
    read_can_file(args.blf)
    tm, tb = [], []
    for _ in range(args.repeat):
        t = time.perf_counter()
        read_mcap(args.mcap, site)
        tm.append(time.perf_counter() - t)
        t = time.perf_counter()
        read_can_file(args.blf)
        tb.append(time.perf_counter() - t)
    print(f"read_mcap best {min(tm):.3f} s, read_can_file (BLF) best {min(tb):.3f} s "
          f"(of {args.repeat})")


if __name__ == "__main__":
    main()
