"""Every figure README quotes, rerun: writes docs/results.md, docs/results.json and README's
result blocks.

    .venv/bin/python benchmarks/results.py                 # the whole chain (~20-30 min, 2 cores)
    .venv/bin/python benchmarks/results.py --quick         # the quick subset (~30 s): checks it
    .venv/bin/python benchmarks/results.py --skip mpc.py   # the whole chain less a benchmark
    .venv/bin/python benchmarks/results.py --readme        # README's blocks from results.json

The whole run (in a temporary workspace, nothing of the caller's is touched):
1. the quick subset, :func:`adt.workflows.headline.headline_figures`: ``adt demo``'s chain
   (300 s of haul-road, 200 s of test, seed 0), the ingested alpha's RMSE against the truth
   and the adapted model's gain on 150 s of soft ground; ``tests/test_headline.py`` checks
   these against docs/results.json in ``make test``;
2. README's chain through the CLI: 800 s of haul-road (seed 0) and 300 s of test (seed 1),
   six models (lagged or static map, truth or EKF labels, paper or learned hyperparameters),
   ``adt validate`` of each on test, ``adt evaluate`` of each on haul-road with truth and EKF
   feedback, v1 also with the operating-point linearisation, on soft ground and on test;
3. the longer benchmarks behind the tables of docs/results.md, their output kept as printed
   (``closed_loop.py`` with the lagged and the static map, ``adapt.py``, ``cautious.py``,
   ``calibration.py``, ``frozen_vy.py``, ``gp_ceiling.py``, ``mpc.py --no-dompc``).

Each figure is stored with its tolerance (relative: closed loop 2 %, open loop 1 %; under
another CPU dispatch on the same machine they moved by 0.03 % and 1e-9 %). README's blocks
between ``<!-- results:NAME -->`` and ``<!-- /results:NAME -->`` are rendered from templates
whose ``{key}`` are figures of docs/results.json; ``tests/test_results.py`` checks that
README holds exactly that rendering. ``--quick`` writes nothing: it compares and exits 1
when a figure moved beyond its tolerance.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import datetime
import json
import platform
import re
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS_JSON = ROOT / "docs" / "results.json"
RESULTS_MD = ROOT / "docs" / "results.md"
README = ROOT / "README.md"
ADT = [sys.executable, "-m", "adt.cli.main"]

CLOSED_LOOP_TOL = 0.02
OPEN_LOOP_TOL = 0.01

# the six models of README's chain: version -> adt train arguments
MODELS: dict[str, tuple[str, list[str]]] = {
    "v1": ("default (lagged 0.3 s, paper hyperparameters), truth labels", []),
    "v2": ("default, EKF alpha labels (a real site's data)", ["--labels", "ekf"]),
    "v3": ("the paper's static map (`--sideslip-lag 0`), truth labels", ["--sideslip-lag", "0"]),
    "v4": ("the paper's static map, EKF labels", ["--sideslip-lag", "0", "--labels", "ekf"]),
    "v5": ("lagged, learned hyperparameters, truth labels", ["--hyperparameters", "learn"]),
    "v6": ("lagged, learned hyperparameters, EKF labels",
           ["--hyperparameters", "learn", "--labels", "ekf"]),
}
BENCHMARKS: list[list[str]] = [
    ["closed_loop.py"], ["closed_loop.py", "--sideslip-lag", "0"], ["adapt.py"],
    ["cautious.py"], ["calibration.py"], ["frozen_vy.py"], ["gp_ceiling.py"],
    ["mpc.py", "--no-dompc"],
]
PAPER = {"paper.graybox.max_m": (0.56, 2), "paper.white_box.max_m": (2.0, 0)}

README_BLOCKS: dict[str, str] = {
    "headline": """\
Gray-box against white-box MPC on `haul-road` (one lap, 560 m at 4-5 m/s, on the dynamic
truck, the paper's Table I settings but 10 for omega_d's rate weight: see
[decision 0013](docs/decisions/0013-active-set-qp.md)), the sideslip model trained on 800 s
of `haul-road` driving (seed 0); max / mean |lateral error| of the front axle [m], and the
ratio of the gray-box MPC's max to the kinematic MPC's:

| MPC | truth feedback | `--feedback ekf` |
| --- | --- | --- |
| kinematic | {haul.truth.kinematic.max_m} / {haul.truth.kinematic.mean_m} | \
{haul.ekf.kinematic.max_m} / {haul.ekf.kinematic.mean_m} |
| kinematic-slip | {haul.truth.kinematic-slip.max_m} / {haul.truth.kinematic-slip.mean_m} | \
{haul.ekf.kinematic-slip.max_m} / {haul.ekf.kinematic-slip.mean_m} |
| gray-box, truth labels (v1) | **{haul.truth.v1.max_m} / {haul.truth.v1.mean_m}** \
({haul.truth.v1.ratio_x}) | **{haul.ekf.v1.max_m} / {haul.ekf.v1.mean_m}** ({haul.ekf.v1.ratio_x}) |
| gray-box, EKF alpha labels: a real site's data (v2) | {haul.truth.v2.max_m} / \
{haul.truth.v2.mean_m} ({haul.truth.v2.ratio_x}) | {haul.ekf.v2.max_m} / {haul.ekf.v2.mean_m} \
({haul.ekf.v2.ratio_x}) |

The paper: {paper.graybox.max_m} m for the gray-box MPC against more than \
{paper.white_box.max_m} m for the others. Open loop on the `test` drive (seed 1, 300 s,
harder than haul-road and outside its range), v1 has alpha MAE {test.v1.alpha_mae_deg} deg
(alpha = 0, the kinematic model: {test.zero.alpha_mae_deg} deg) and v_y error
{test.v1.vy_err_mean_pct} % mean, {test.v1.vy_err_max_pct} % max.""",
    "demo": """\
| `adt demo` | figure |
| --- | --- |
| MPC on haul-road, max / mean lateral error: kinematic | {demo.kinematic.lat_err_max_m} / \
{demo.kinematic.lat_err_mean_m} m |
| kinematic-slip | {demo.kinematic-slip.lat_err_max_m} / {demo.kinematic-slip.lat_err_mean_m} m |
| gray-box | **{demo.graybox.lat_err_max_m} / {demo.graybox.lat_err_mean_m} m** |
| alpha MAE, held-out haul-road / test | {demo.heldout.alpha_mae_deg} / \
{demo.test.alpha_mae_deg} deg (alpha = 0 on test: {demo.test.zero_alpha_mae_deg}) |
| v_y error on test, mean / max | {demo.test.vy_err_mean_pct} / {demo.test.vy_err_max_pct} % |

`make test` holds these (`tests/test_headline.py`): the gray-box MPC's max and mean are at
most half the kinematic MPC's, and the ingested alpha (EKF + RTS smoother, RMSE
{ingest.haul_road.alpha_rmse_deg} deg against the truth), the held-out alpha MAE and the
adapted model's gain on soft ground (prequential alpha MAE {adapt.soft_ground.frozen_alpha_mae_deg}
deg frozen, {adapt.soft_ground.adapted_alpha_mae_deg} deg adapting: \
{adapt.soft_ground.gain_x}x) are bounded.""",
}
DECIMALS = {"_m": 3, "max_m": 2, "_deg": 3, "_pct": 1, "_x": 2}


def _decimals(key: str) -> int:
    if key in PAPER:
        return PAPER[key][1]
    if key.endswith("max_m"):
        return 2
    if key.endswith("max_deg"):
        return 2
    for suffix, d in DECIMALS.items():
        if key.endswith(suffix):
            return d
    raise KeyError(f"no display precision for figure '{key}'")


def _tolerance(key: str) -> float:
    """Relative tolerance of a figure: closed loop (lateral errors, their ratios) 2 %,
    open loop (alpha, v_y, the adaptation gain) 1 %."""
    closed = key.endswith(("_m", "ratio_x", "over_kinematic.max_x", "over_kinematic.mean_x"))
    return CLOSED_LOOP_TOL if closed else OPEN_LOOP_TOL


def _entry(key: str, value: float | None, quick: bool, command: str) -> dict[str, Any]:
    d = _decimals(key)
    return {"value": value, "shown": None if value is None else f"{value:.{d}f}",
            "tolerance": None if value is None else _tolerance(key) * abs(value),
            "relative_tolerance": _tolerance(key), "quick": quick, "command": command}


def render(template: str, figures: dict[str, dict[str, Any]]) -> str:
    """A README block: each ``{key}`` replaced by that figure's ``shown`` text."""
    def sub(m: re.Match[str]) -> str:
        shown = figures[m.group(1)]["shown"]
        if shown is None:
            raise ValueError(f"figure {m.group(1)} has no value")
        return str(shown)
    return re.sub(r"\{([a-z0-9_.\-]+)\}", sub, template)


def _machine() -> dict[str, Any]:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numpy

    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": numpy.__version__, "system": f"{platform.system()} {platform.release()}"}


def _commit() -> dict[str, Any]:
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    dirty = git("status", "--porcelain", "--", "src", "benchmarks")
    return {"hash": git("rev-parse", "HEAD"), "src_or_benchmarks_modified": bool(dirty)}


class Cli:
    """``adt`` in a subprocess with ``ADT_HOME`` set; remembers every command it ran."""

    def __init__(self, home: Path) -> None:
        self.home = home
        self.commands: list[str] = []

    def __call__(self, *args: str) -> dict[str, Any]:
        shown = [a.replace(str(self.home) + "/", "") for a in args]
        self.commands.append("adt " + shlex.join(shown))
        env = {**os.environ, "ADT_HOME": str(self.home)}
        proc = subprocess.run([*ADT, *args, "--json"], env=env, capture_output=True,
                              text=True, cwd=self.home)
        if proc.returncode != 0:
            sys.exit(f"adt {' '.join(args)} failed ({proc.returncode}): {proc.stderr.strip()}")
        out: dict[str, Any] = json.loads(proc.stdout)
        return out


def quick_figures(say: Any = print) -> dict[str, float | None]:
    from adt.workflows.headline import headline_figures

    with tempfile.TemporaryDirectory(prefix="adt-results-") as tmp:
        return headline_figures(Path(tmp), say=lambda m: say(f"  {m}")).figures


def chain_figures(say: Any = print) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """README's chain through the CLI: figure key -> entry, and the commands run."""
    out: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="adt-results-") as tmp:
        home = Path(tmp)
        adt = Cli(home)
        adt("simulate", "--track", "haul-road", "--duration", "800", "--seed", "0", "--out",
            str(home / "haul.mcap"), "--quiet")
        adt("simulate", "--track", "test", "--duration", "300", "--seed", "1", "--out",
            str(home / "test.mcap"), "--quiet")
        h = adt("ingest", str(home / "haul.mcap"), "--quiet")["id"]
        t = adt("ingest", str(home / "test.mcap"), "--quiet")["id"]
        say(f"  datasets {h} (haul-road 800 s), {t} (test 300 s)")

        def put(key: str, value: float | None, command: str) -> None:
            out[key] = _entry(key, value, False, command)

        for v, (_, args) in MODELS.items():
            r = adt("train", "--data", h, *args, "--quiet")
            if r["version"] != v:
                sys.exit(f"expected {v}, adt train registered {r['version']}")
            put(f"train.{v}.heldout_alpha_mae_deg", r["metrics"]["alpha_mae_deg"],
                adt.commands[-1])
            val = adt("validate", "--model", v, "--data", t, "--quiet")
            for k in ("alpha_mae_deg", "alpha_small_mae_deg", "alpha_max_deg",
                      "vy_err_mean_pct", "vy_err_max_pct"):
                put(f"test.{v}.{k}", val[k], adt.commands[-1])
            if v == "v1":
                put("test.zero.alpha_mae_deg", val["zero_alpha_mae_deg"], adt.commands[-1])
            say(f"  {v}: trained, validated on test (alpha MAE {val['alpha_mae_deg']:.3f} deg)")

        def evaluate(prefix: str, model: str, controllers: str, *extra: str) -> None:
            c = adt("evaluate", "--model", model, "--track", extra[0] if extra else "haul-road",
                    "--controllers", controllers, "--quiet", *extra[1:], "--out",
                    str(home / f"report-{len(adt.commands)}"))["controllers"]
            for name, m in c.items():
                tag = model if name == "graybox" else name
                put(f"{prefix}.{tag}.max_m", m["lat_err_max_m"], adt.commands[-1])
                put(f"{prefix}.{tag}.mean_m", m["lat_err_mean_m"], adt.commands[-1])

        for fb in ("truth", "ekf"):
            evaluate(f"haul.{fb}", "v1", "kinematic,kinematic-slip,graybox", "haul-road",
                     "--feedback", fb)
            for v in list(MODELS)[1:]:
                evaluate(f"haul.{fb}", v, "graybox", "haul-road", "--feedback", fb)
            kin = out[f"haul.{fb}.kinematic.max_m"]["value"]
            for v in MODELS:
                put(f"haul.{fb}.{v}.ratio_x", out[f"haul.{fb}.{v}.max_m"]["value"] / kin,
                    out[f"haul.{fb}.{v}.max_m"]["command"])
            say(f"  closed loop, {fb} feedback: done")
        all3 = "kinematic,kinematic-slip,graybox"
        evaluate("op_point", "v1", all3, "haul-road", "--linearisation", "operating-point")
        evaluate("soft_ground", "v1", all3, "haul-road", "--site", "soft-ground")
        evaluate("test_track", "v1", all3, "test")
        for prefix in ("op_point", "soft_ground", "test_track"):
            put(f"{prefix}.v1.ratio_x", out[f"{prefix}.v1.max_m"]["value"]
                / out[f"{prefix}.kinematic.max_m"]["value"], out[f"{prefix}.v1.max_m"]["command"])
        return out, adt.commands


def run_benchmark(args: list[str]) -> tuple[str, float]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / args[0]), *args[1:]],
                          capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        sys.exit(f"benchmarks/{shlex.join(args)} failed ({proc.returncode}): "
                 f"{proc.stderr.strip()[-2000:]}")
    return proc.stdout.rstrip(), time.perf_counter() - t0


def _md_table(rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(rows[0]) + " |", "| " + " | ".join("---" for _ in rows[0]) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    return "\n".join(lines)


def write_markdown(doc: dict[str, Any], benchmarks: list[dict[str, Any]]) -> str:
    f = doc["figures"]

    def s(key: str) -> str:
        e = f.get(key)
        return "-" if e is None or e["shown"] is None else str(e["shown"])

    m = doc["machine"]
    parts = [
        "# Results",
        "",
        "Written by `.venv/bin/python benchmarks/results.py` (do not edit by hand); the "
        "figures with their tolerances are in [results.json](results.json), README quotes "
        "some of them (checked by `tests/test_results.py`), and `make test` reruns the "
        "quick ones (`tests/test_headline.py`).",
        "",
        f"- date: {doc['date']}",
        f"- machine: {m['cpu']}, {m['cores']} cores; {m['system']}, Python {m['python']}, "
        f"numpy {m['numpy']}",
        f"- commit: {doc['commit']['hash']}"
        + (" (src or benchmarks modified)" if doc["commit"]["src_or_benchmarks_modified"]
           else "")
        + (f"; {doc['commit']['hash_at_end']} when it ended (the tree moved during the run)"
           if doc["commit"].get("hash_at_end", doc["commit"]["hash"]) != doc["commit"]["hash"]
           else ""),
        f"- run time: {doc['run_s']:.0f} s",
        "- tolerance: relative, closed loop (lateral errors and their ratios) "
        f"{CLOSED_LOOP_TOL:.0%}, open loop {OPEN_LOOP_TOL:.0%}",
        "",
        "## Quick subset (`make test` checks it)",
        "",
        "`adt.workflows.headline.headline_figures`: `adt demo`'s chain (300 s of haul-road, "
        "200 s of test, seed 0; MPC on one lap of haul-road, truth feedback), the ingested "
        "alpha against the truth, and the demo model adapting on 150 s of soft ground "
        "(seed 1; prequential alpha MAE, learning from the EKF's labels).",
        "",
        _md_table([["figure", "value", "tolerance"]] + [
            [k, s(k), f"{e['tolerance']:.2g}" if e["tolerance"] is not None else "-"]
            for k, e in f.items() if e["quick"]]),
    ]
    if any(not e["quick"] for e in f.values() if e["command"] != "reference"):
        parts += [
            "",
            "## README's chain: 800 s of haul-road (seed 0), 300 s of test (seed 1)",
            "",
            "Closed loop on one lap of haul-road, max / mean |lateral error| [m] (gray-box "
            "max / kinematic max):",
            "",
            _md_table([["MPC", "truth feedback", "`--feedback ekf`"]]
                      + [[n, f"{s(f'haul.truth.{n}.max_m')} / {s(f'haul.truth.{n}.mean_m')}",
                          f"{s(f'haul.ekf.{n}.max_m')} / {s(f'haul.ekf.{n}.mean_m')}"]
                         for n in ("kinematic", "kinematic-slip")]
                      + [[f"gray-box {v}: {desc}",
                          f"{s(f'haul.truth.{v}.max_m')} / {s(f'haul.truth.{v}.mean_m')} "
                          f"({s(f'haul.truth.{v}.ratio_x')})",
                          f"{s(f'haul.ekf.{v}.max_m')} / {s(f'haul.ekf.{v}.mean_m')} "
                          f"({s(f'haul.ekf.{v}.ratio_x')})"]
                         for v, (desc, _) in MODELS.items()]),
            "",
            "v1 elsewhere (truth feedback), max / mean [m]:",
            "",
            _md_table([["case", "kinematic", "kinematic-slip", "gray-box v1 (ratio)"]]
                      + [[label, *(f"{s(f'{p}.{n}.max_m')} / {s(f'{p}.{n}.mean_m')}"
                                   for n in ("kinematic", "kinematic-slip")),
                          f"{s(f'{p}.v1.max_m')} / {s(f'{p}.v1.mean_m')} "
                          f"({s(f'{p}.v1.ratio_x')})"]
                         for p, label in (("op_point", "`--linearisation operating-point`"),
                                          ("soft_ground", "`--site soft-ground`"),
                                          ("test_track", "`--track test`"))]),
            "",
            "Open loop on test (`adt validate`), and each model's held-out haul-road alpha "
            f"MAE; alpha = 0 (the kinematic model) has alpha MAE {s('test.zero.alpha_mae_deg')}"
            " deg on test:",
            "",
            _md_table([["model", "held-out haul-road alpha MAE [deg]", "test alpha MAE [deg]",
                        "MAE where abs(alpha) < 10 deg", "alpha max err [deg]",
                        "v_y err mean / max [%]"]]
                      + [[f"{v}: {desc}", s(f"train.{v}.heldout_alpha_mae_deg"),
                          s(f"test.{v}.alpha_mae_deg"), s(f"test.{v}.alpha_small_mae_deg"),
                          s(f"test.{v}.alpha_max_deg"),
                          f"{s(f'test.{v}.vy_err_mean_pct')} / {s(f'test.{v}.vy_err_max_pct')}"]
                         for v, (desc, _) in MODELS.items()]),
            "",
            "Commands (in a temporary `ADT_HOME`; each also with `--json`):",
            "",
            "```",
            *doc["commands"],
            "```",
        ]
    for b in benchmarks:
        parts += ["", f"## `benchmarks/{b['command']}` ({b['seconds']:.0f} s)", "", "```",
                  b["output"], "```"]
    return "\n".join(parts) + "\n"


def update_readme(figures: dict[str, dict[str, Any]]) -> None:
    text = README.read_text(encoding="utf-8")
    for name, template in README_BLOCKS.items():
        begin, end = f"<!-- results:{name} -->", f"<!-- /results:{name} -->"
        if begin not in text or end not in text:
            print(f"README.md has no {begin} ... {end} block: not updated", file=sys.stderr)
            continue
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = f"{head}{begin}\n{render(template, figures)}\n{end}{tail}"
    README.write_text(text, encoding="utf-8")


def check_quick(figures: dict[str, float | None]) -> int:
    stored = json.loads(RESULTS_JSON.read_text(encoding="utf-8"))["figures"]
    bad = 0
    print(f"{'figure':48} {'stored':>10} {'now':>10} {'tolerance':>10}")
    for key, now in figures.items():
        e = stored.get(key)
        if e is None:
            print(f"{key:48} {'-':>10} {now!s:>10}  not in {RESULTS_JSON.name}")
            bad += 1
            continue
        ok = (e["value"] is None and now is None) or (
            e["value"] is not None and now is not None
            and abs(now - e["value"]) <= e["tolerance"])
        bad += not ok
        tol = "-" if e["tolerance"] is None else f"{e['tolerance']:.2g}"
        print(f"{key:48} {e['value']!s:>10.8} {now!s:>10.8} {tol:>10}"
              f"{'' if ok else '  MOVED'}")
    return 1 if bad else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="the quick subset only; compare with docs/results.json, write nothing")
    ap.add_argument("--skip", nargs="+", default=[], metavar="SCRIPT",
                    help="benchmark scripts to leave out of the whole run (e.g. mpc.py)")
    ap.add_argument("--readme", action="store_true",
                    help="only render README's blocks again from docs/results.json")
    a = ap.parse_args()
    if a.readme:  # the stored figures, this script's templates (kept in results.json too)
        doc = json.loads(RESULTS_JSON.read_text(encoding="utf-8"))
        if doc.get("readme_blocks") != README_BLOCKS:
            doc["readme_blocks"] = README_BLOCKS
            RESULTS_JSON.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        update_readme(doc["figures"])
        return
    t0 = time.perf_counter()
    start = _commit()
    print("quick subset (adt.workflows.headline)", flush=True)
    quick = quick_figures()
    if a.quick:
        sys.exit(check_quick(quick))
    figures = {k: _entry(k, v, True, "adt.workflows.headline.headline_figures")
               for k, v in quick.items()}
    print("README's chain (adt CLI)", flush=True)
    chain, commands = chain_figures()
    figures.update(chain)
    for key, (value, _) in PAPER.items():
        figures[key] = {**_entry(key, value, False, "reference"), "tolerance": 0.0}
    benchmarks = []
    for args in BENCHMARKS:
        if args[0] in a.skip:
            continue
        print(f"benchmarks/{shlex.join(args)}", flush=True)
        output, seconds = run_benchmark(args)
        benchmarks.append({"command": shlex.join(args), "seconds": seconds, "output": output})
    doc = {"date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
           "machine": _machine(), "commit": {**start, "hash_at_end": _commit()["hash"]},
           "run_s": time.perf_counter() - t0,
           "commands": commands, "skipped": a.skip,
           "readme_blocks": README_BLOCKS, "figures": figures}
    RESULTS_JSON.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    RESULTS_MD.write_text(write_markdown(doc, benchmarks), encoding="utf-8")
    update_readme(figures)
    print(f"wrote {RESULTS_MD.relative_to(ROOT)}, {RESULTS_JSON.relative_to(ROOT)}, README's "
          f"blocks ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
