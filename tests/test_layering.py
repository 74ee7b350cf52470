"""The layers of docs/architecture.md: every import in src/adt (lazy ones included) against the
table, and what importing each package loads, in fresh interpreters."""

from __future__ import annotations

import ast
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "adt"


def _layers() -> dict[str, tuple[set[str], set[str]]]:
    """package -> (adt packages it may import, ``package.module`` for one module of a package
    only; third-party packages it must never load)."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    out = {}
    for line in section.splitlines():
        m = re.match(r"\| `(\w+)` \|[^|]*\|([^|]*)\|([^|]*)\|$", line.strip())
        if m:
            def names(cell: str) -> set[str]:
                return {n.strip() for n in cell.split(",") if n.strip() not in ("", "-")}
            out[m.group(1)] = (names(m.group(2)), names(m.group(3)))
    return out


LAYERS = _layers()


def _package_of(path: Path) -> str:
    return path.relative_to(SRC).parts[0].removesuffix(".py")


def _adt_imports(path: Path) -> set[tuple[str, int]]:
    """(module below ``adt``, line) of every import of ``adt.<...>`` in ``path``."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            mods = [node.module]
        else:
            continue
        found |= {(m.removeprefix("adt."), node.lineno) for m in mods if m.startswith("adt.")}
    return found


def _allowed(pkg: str, module: str) -> bool:
    """Whether package ``pkg`` may import ``module`` (dotted, below ``adt``)."""
    target = module.split(".")[0]
    return target == pkg or any(
        entry == target or module == entry or module.startswith(entry + ".")
        for entry in LAYERS[pkg][0])


def test_the_table_names_every_package() -> None:
    packages = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    packages |= {p.stem for p in SRC.glob("*.py") if p.stem != "__init__"}
    assert packages == set(LAYERS)
    for pkg, (may, _) in LAYERS.items():
        assert {entry.split(".")[0] for entry in may} <= set(LAYERS), pkg
        for entry in may:
            if "." in entry:  # one module of a package: it exists
                assert (SRC / (entry.replace(".", "/") + ".py")).is_file(), (pkg, entry)


def test_every_import_follows_the_table() -> None:
    wrong = []
    for path in sorted(SRC.rglob("*.py")):
        if path == SRC / "__init__.py":
            assert not _adt_imports(path)
            continue
        pkg = _package_of(path)
        for module, line in sorted(_adt_imports(path)):
            if not _allowed(pkg, module):
                wrong.append(f"{path.relative_to(ROOT)}:{line}: {pkg} imports {module}")
    assert wrong == []


def test_a_module_entry_allows_that_module_and_no_other() -> None:
    assert _allowed("sideslip", "registry.layout")
    assert not _allowed("sideslip", "registry")  # from adt.registry import ...: the package
    assert not _allowed("sideslip", "registry.store")
    assert not _allowed("sideslip", "registry.layout_extra")
    assert _allowed("cli", "registry.store")


def _modules_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys; print('\\n'.join(sys.modules))"],
        capture_output=True, text=True, check=True, timeout=120,
    ).stdout
    return set(out.split())


def _all_modules(pkg: str) -> list[str]:
    path = SRC / pkg
    if not path.is_dir():
        return [f"adt.{pkg}"]
    return [f"adt.{pkg}", *(m.name for m in pkgutil.walk_packages([str(path)], f"adt.{pkg}.")
                            if not m.name.endswith("__main__"))]


@pytest.mark.parametrize("pkg", [p for p, (_, never) in LAYERS.items() if never])
def test_importing_a_package_never_loads_what_the_table_forbids(pkg: str) -> None:
    never = LAYERS[pkg][1]
    loaded = _modules_after("\n".join(f"import {m}" for m in _all_modules(pkg)))
    assert sorted(m for m in loaded if m.split(".")[0] in never) == []


_MODULE_ENTRIES = [(pkg, entry) for pkg, (may, _) in LAYERS.items() for entry in may
                   if "." in entry]


@pytest.mark.parametrize(("pkg", "entry"), _MODULE_ENTRIES)
def test_importing_a_package_loads_of_a_module_entry_that_module_only(pkg: str, entry: str
                                                                      ) -> None:
    """``sideslip`` may import ``registry.layout``: importing all of sideslip loads of
    ``adt.registry`` the package's ``__init__`` and that module, nothing else."""
    other = "adt." + entry.split(".")[0]
    allowed = {other, f"adt.{entry}"}
    loaded = _modules_after("\n".join(f"import {m}" for m in _all_modules(pkg)))
    assert sorted(m for m in loaded if m.split(".")[:2] == other.split(".")
                  and m not in allowed) == []


@pytest.mark.parametrize("module", ["validation", "calibration", "export", "plots"])
def test_scoring_a_model_never_loads_torch(module: str) -> None:
    """Validation scores the numpy runtime: ``adt validate`` and the retrain gate need no torch."""
    assert "torch" not in _modules_after(f"import adt.gp_training.{module}")


def test_closed_loop_with_a_trained_model_runs_without_torch(tmp_path: Path) -> None:
    """Train and export kernel data, then block torch and run the gray-box closed loop."""
    code = """
import sys
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("torch blocked")
sys.meta_path.insert(0, _Block())
import numpy as np
from adt.sideslip import SideslipRuntime
from adt.evaluation.comparison import evaluate
from adt.tracks.files import load_track
from adt.evaluation.settings import ClosedLoopSettings
"""
    # build kernel data with the training side in a separate process, then load without torch
    build = f"""
import numpy as np
from pathlib import Path
from adt.gp_training.model import SideslipGP
from adt.gp_training.settings import GpSettings
rng = np.random.default_rng(0)
z = np.column_stack([rng.uniform(-0.7, 0.7, 300), rng.uniform(-0.2, 0.2, 300),
                     rng.uniform(3, 5, 300)])
a = -0.01 * z[:, 2] ** 2 * np.sin(z[:, 0])
gp = SideslipGP(GpSettings(hyperparameters="learn", max_points=200, restarts=1,
                            sideslip_lag_s=0.0)).fit_arrays(z, a)
gp.export().save(Path(r"{tmp_path}"))
"""
    subprocess.run([sys.executable, "-c", build], check=True, timeout=300)
    run = code + f"""
rt = SideslipRuntime.from_files(r"{tmp_path}/kernel.npz", r"{tmp_path}/kernel.json")
res = evaluate(load_track("haul-road"), ["graybox"], sideslip_model=rt,
               closed_loop=ClosedLoopSettings(duration=3.0))
assert res.metrics["graybox"].mpc_steps > 0
assert "torch" not in sys.modules
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", run], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("ok")


def _module_imports() -> dict[str, set[str]]:
    """module of src/adt -> the modules of src/adt it imports (lazy and TYPE_CHECKING ones
    included; ``from pkg import name`` counts as importing ``pkg.name`` if that is a module)."""
    names = {}
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {}
    for name, path in names.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
        graph[name] = {m for m in found if m in names and m != name}
    return graph


def test_no_two_modules_import_each_other() -> None:
    graph = _module_imports()
    assert len(graph) > 100
    pairs = sorted({tuple(sorted((a, b))) for a in graph for b in graph[a] if a in graph[b]})
    assert pairs == []


def _deep_imports(pkg: str, source: str) -> list[tuple[str, int]]:
    """(module below ``adt``, line) of every import in ``source`` (a module of package
    ``pkg``) that reaches past another package's face: ``adt.<q>.<module>``, or
    ``from adt.<q> import <module>``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            base = SRC.joinpath(*node.module.split(".")[1:])
            mods = [node.module, *(f"{node.module}.{a.name}" for a in node.names
                                   if (base / f"{a.name}.py").is_file()
                                   or (base / a.name / "__init__.py").is_file())]
        else:
            continue
        for mod in mods:
            parts = mod.split(".")
            if parts[0] == "adt" and len(parts) > 2 and parts[1] != pkg:
                found.append((".".join(parts[1:]), node.lineno))
    return found


def test_other_packages_are_used_through_their_faces() -> None:
    """A package imports another one's public face (``from adt.vehicle import
    VehicleParams``), never its modules, except a ``package.module`` entry of the table."""
    deep = []
    for path in sorted(SRC.rglob("*.py")):
        if path.parent == SRC:
            continue
        pkg = _package_of(path)
        for module, line in _deep_imports(pkg, path.read_text(encoding="utf-8")):
            if module not in LAYERS[pkg][0]:
                deep.append(f"{path.relative_to(ROOT)}:{line}: {pkg} imports adt.{module}")
    assert deep == []


def test_a_deep_import_is_found() -> None:
    """The check above sees imports inside functions and ``from adt.q import module``; a
    package's own modules and other packages' faces pass."""
    code = ("def f():\n    from adt.vehicle.params import VehicleParams\n"
            "from adt.vehicle import params\nfrom adt.vehicle import VehicleParams\n"
            "import adt.pipeline.can.dbc\nfrom adt.controller.mpc import LtvMpc\n")
    assert sorted(_deep_imports("controller", code)) == [
        ("pipeline.can.dbc", 5), ("vehicle.params", 2), ("vehicle.params", 3)]
