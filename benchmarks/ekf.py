"""The compiled EKF over a drive: this tree's loop against another tree's, in one run.

    python benchmarks/ekf.py --other /tmp/ekf-before/src            # 10 min of haul-road
    python benchmarks/ekf.py --other OLD/src --mcap drive.mcap --rounds 9
    python benchmarks/ekf.py --datasets ds-before ds-after          # two datasets, exactly

Ingests the drive once (this tree) and records the arguments of every segment's
``ekf_loop`` call; then runs this tree's :func:`adt.estimation.compiled.ekf_loop` and the
other tree's (``adt/estimation/compiled.py``, or ``kernel.py`` before its rename, loaded
from its file) over those segments in alternating rounds (ABAB..., then BABA...), best of
N each, after a warm-up that compiles both. Prints the seconds, ns per filter step, the
ratio, whether the two loops' outputs (priors, posteriors, covariances, counts) are
bit-identical, and whether the two trees' RTS passes over those outputs are.
``--datasets`` compares every column of two datasets bit for bit instead.
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

_ADT = str(Path(sys.executable).with_name("adt"))
_OUTPUTS = slice(14, 19)  # xs_prior, xs_post, ps_post, updates, outliers


def load_other(src: Path, workdir: Path) -> ModuleType:
    """The other tree's compiled EKF module: its file under ``src``, copied to ``workdir`` and
    imported from there (so numba's cache of it under its own name is not reused; its
    ``adt`` imports, if any, resolve to this tree)."""
    for name in ("compiled.py", "kernel.py"):
        path = src / "adt" / "estimation" / name
        if path.is_file():
            copy = workdir / "ekf_other.py"
            shutil.copyfile(path, copy)
            spec = importlib.util.spec_from_file_location("ekf_other", copy)
            if spec is None or spec.loader is None:
                raise SystemExit(f"{path}: cannot load")
            mod = importlib.util.module_from_spec(spec)
            sys.modules["ekf_other"] = mod
            spec.loader.exec_module(mod)
            return mod
    raise SystemExit(f"{src}: no adt/estimation/compiled.py or kernel.py there")


def record_calls(mcap: Path, workdir: Path) -> list[tuple[Any, ...]]:
    """Ingest ``mcap`` with this tree; the arguments of each segment's ``ekf_loop`` call."""
    import adt.estimation.filter as filt
    from adt.pipeline.ingestion import ingest
    from adt.pipeline.site import load_site

    calls: list[tuple[Any, ...]] = []
    loop = filt.ekf_loop

    def recording(*args: Any) -> None:
        calls.append(tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args))
        loop(*args)

    filt.ekf_loop = recording
    try:
        res = ingest([mcap], load_site(), out=workdir / "ds")
    finally:
        filt.ekf_loop = loop
    if res.rejected:
        raise SystemExit(f"rejected: {res.rejected[0].reason}")
    return calls


def run(loop: Any, calls: list[tuple[Any, ...]]) -> tuple[float, list[list[np.ndarray]]]:
    """Seconds for ``loop`` over every recorded segment (fresh outputs), and its outputs."""
    outs = [[np.zeros_like(a) for a in c[_OUTPUTS]] for c in calls]
    t0 = time.perf_counter()
    for c, o in zip(calls, outs, strict=True):
        loop(*c[:14], *o)
    return time.perf_counter() - t0, outs


def identical(a: list[list[np.ndarray]], b: list[list[np.ndarray]]) -> tuple[bool, float]:
    """(bit-identical, largest absolute difference) of two loops' outputs."""
    same, worst = True, 0.0
    for oa, ob in zip(a, b, strict=True):
        for x, y in zip(oa, ob, strict=True):
            same &= x.tobytes() == y.tobytes()
            worst = max(worst, float(np.max(np.abs(x.astype(float) - y.astype(float)))))
    return same, worst


def _same_column(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit for numbers (so -0.0 and NaN payloads count); element-wise otherwise
    (an object array's bytes are pointers)."""
    if a.dtype.kind in "fiub" or b.dtype.kind in "fiub":
        return a.dtype == b.dtype and a.tobytes() == b.tobytes()
    return a.shape == b.shape and bool(np.all(a == b))


def smoothers_identical(this: ModuleType, other: ModuleType, calls: list[tuple[Any, ...]],
                        outs: list[list[np.ndarray]]) -> bool:
    """Whether the two modules' RTS passes (``rts_model``, ``rts_means``) give bit-identical
    means (and variances) over each segment's EKF trace; ``rts_means`` gets priors'
    covariances P_post + diag(q) (any positive definite ones serve: both get the same)."""
    same = True
    for c, (xs_prior, xs_post, ps_post, _, _) in zip(calls, outs, strict=True):
        t, q, l1, l2 = np.unique(c[0]), c[5], c[9], c[10]
        if t.size != xs_post.shape[0]:
            raise SystemExit("the segment's distinct event times are not its filter steps")
        p_prior = ps_post + np.diag(q)
        res = []
        for mod in (this, other):
            xs, var, xm = (np.empty_like(xs_post) for _ in range(3))
            mod.rts_model(t, xs_prior, xs_post, ps_post, q, l1, l2, xs, var)
            mod.rts_means(t, xs_prior, p_prior, xs_post, ps_post, l1, l2, xm)
            res.append(xs.tobytes() + var.tobytes() + xm.tobytes())
        same &= res[0] == res[1]
    return same


def compare_datasets(a: Path, b: Path) -> None:
    """Every column of two datasets, bit for bit; prints each that differs."""
    from adt.pipeline.dataset import load_dataset

    da, db = load_dataset(a), load_dataset(b)
    names = da.table.column_names
    if names != db.table.column_names or len(da) != len(db):
        raise SystemExit(f"columns or rows differ: {len(da)} vs {len(db)} rows")
    differ = [n for n in names if not _same_column(da.column(n), db.column(n))]
    for n in differ:
        a, b = da.column(n), db.column(n)
        if a.dtype.kind in "fiub" and b.dtype.kind in "fiub":
            d = np.max(np.abs(a.astype(float) - b.astype(float)))
            print(f"{n}: differs, max |difference| {d:.3e}")
        else:
            print(f"{n}: differs")
    print(f"{len(names)} columns x {len(da)} rows: "
          + ("bit-identical" if not differ else f"{len(differ)} columns differ"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", type=Path, help="the other tree's src folder")
    ap.add_argument("--mcap", type=Path, help="drive to filter (default: simulate one)")
    ap.add_argument("--minutes", type=float, default=10.0, help="simulated drive [min]")
    ap.add_argument("--rounds", type=int, default=7, help="rounds of each loop (best of)")
    ap.add_argument("--datasets", type=Path, nargs=2, help="compare two datasets instead")
    args = ap.parse_args()
    if args.datasets:
        compare_datasets(*args.datasets)
        return
    if args.other is None:
        ap.error("--other is required (or --datasets)")
    import adt.estimation.compiled as this_mod
    from adt.estimation.compiled import ekf_loop

    with tempfile.TemporaryDirectory() as tmp:
        other_mod = load_other(args.other, Path(tmp))
        other = other_mod.ekf_loop
        mcap = args.mcap
        if mcap is None:
            mcap = Path(tmp) / "drive.mcap"
            subprocess.run([_ADT, "simulate", "--track", "haul-road", "--duration",
                            str(args.minutes * 60), "--seed", "3", "--out", str(mcap),
                            "--quiet"], check=True)
        calls = record_calls(mcap, Path(tmp))
        steps = sum(c[14].shape[0] for c in calls)
        run(ekf_loop, calls[:1])  # compile both (or load them from numba's cache)
        run(other, calls[:1])
        best = {"this": np.inf, "other": np.inf}
        outs: dict[str, list[list[np.ndarray]]] = {}
        for k in range(args.rounds):
            order = [("this", ekf_loop), ("other", other)]
            for name, loop in order if k % 2 == 0 else order[::-1]:
                s, outs[name] = run(loop, calls)
                best[name] = min(best[name], s)
        same, worst = identical(outs["this"], outs["other"])
        rts_same = smoothers_identical(this_mod, other_mod, calls, outs["this"])
    print(f"EKF over {len(calls)} segments, {steps} steps; best of {args.rounds} rounds each")
    for name in ("other", "this"):
        print(f"{name:<6} {best[name]:8.4f} s  {best[name] / steps * 1e9:7.1f} ns/step")
    print(f"this / other: {best['this'] / best['other']:.3f}")
    print("outputs: " + ("bit-identical" if same else f"differ, max |difference| {worst:.3e}"))
    print("RTS passes (rts_model, rts_means) over them: "
          + ("bit-identical" if rts_same else "differ"))


if __name__ == "__main__":
    main()
