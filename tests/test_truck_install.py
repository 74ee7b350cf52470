"""The truck side installs and runs with numpy and nothing else.

A wheel of this checkout goes into a fresh venv (``python -m venv --without-pip``: no pip, no
setuptools) whose only other package is numpy: the very numpy files of the test's venv, put on
the new venv's path through a ``.pth`` file that names a folder holding nothing but numpy's
installed files (its RECORD). pip installs the wheel there with ``--no-index``, so it must find
every requirement of the base distribution already installed: numpy alone satisfies them or the
install fails. In that venv a model is loaded from a registry folder, from a served registry
(the server of ``adt serve`` on 127.0.0.1 and a free port, a thread of this process), and from
the truck's verified cache once the server is stopped; and the ``adt`` console script says in
one line that the command line needs the ``cli`` extra (exit 2).
"""

from __future__ import annotations

import importlib.metadata
import json
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from collections.abc import Iterator
from email.parser import Parser
from pathlib import Path

import numpy as np
import pytest

from adt.registry import LocalRegistry, ModelMetadata
from adt.registry.server import BackgroundServer
from adt.registry.tokens import TokenEntry, TokenStore, hash_token
from adt.sideslip import SideslipRuntime
from adt.sideslip.kernel_format import encode

ROOT = Path(__file__).resolve().parents[1]
TRUCK = "truck-secret"
Z = [[0.1, 0.02, 4.0], [-0.3, -0.05, 3.5], [0.0, 0.0, 5.0]]
# one worker builds the module's fixture once under xdist
pytestmark = pytest.mark.xdist_group("truck-install")

# Run by the venv's python: load a model as a truck would, print what it got as JSON.
CHILD = r'''
import json, sys, warnings
mode, source, cache = sys.argv[1], sys.argv[2], sys.argv[3] or None
from adt.sideslip import SideslipRuntime
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    rt = SideslipRuntime.from_registry(source, "production", cache=cache, token=sys.argv[4],
                                       timeout_s=1.0)
    z = json.loads(sys.argv[5])
    mean, std = rt.mean(z), rt.predictive_std(z)
third_party = sorted({m.split(".")[0] for m in sys.modules} - set(sys.stdlib_module_names)
                     - {"__main__"})
import adt
print(json.dumps({"version": rt.version, "offline": rt.offline, "mean": mean.tolist(),
                  "std": std.tolist(), "warnings": [type(w.message).__name__ for w in caught],
                  "third_party": third_party, "adt_file": adt.__file__}))
'''


def _numpy_only_folder(dest: Path) -> Path:
    """A folder with links to numpy's installed files (from its RECORD) and nothing else."""
    dist = importlib.metadata.distribution("numpy")
    tops = {Path(str(f)).parts[0] for f in dist.files or [] if not str(f).startswith("..")}
    dest.mkdir()
    for top in sorted(tops):
        (dest / top).symlink_to(Path(str(dist.locate_file(top))))
    return dest


@pytest.fixture(scope="module")
def truck_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with this checkout's wheel and numpy only; its python."""
    tmp = tmp_path_factory.mktemp("truck")
    # build from a copy: an in-tree build would write build/ and *.egg-info into the checkout
    tree = tmp / "tree"
    (tree / "src").mkdir(parents=True)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, tree / name)
    shutil.copytree(ROOT / "src" / "adt", tree / "src" / "adt",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--no-build-isolation", "-w", str(tmp / "wheels"), str(tree)],
                   check=True, timeout=120, capture_output=True)
    [wheel] = (tmp / "wheels").glob("adt_graybox-*.whl")
    venv = tmp / "venv"
    made = subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)],
                          capture_output=True, text=True, timeout=60)
    if made.returncode != 0:
        pytest.skip(f"cannot create a venv here: {made.stderr.strip()[-300:]}")
    python = venv / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; "
                              "print(sysconfig.get_path('purelib'))"],
                             capture_output=True, text=True, check=True).stdout.strip()
    numpy_only = _numpy_only_folder(tmp / "numpy-only")
    Path(purelib, "numpy-only.pth").write_text(f"{numpy_only}\n", encoding="utf-8")
    out = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                          "--quiet", "--no-index", "--no-cache-dir", str(wheel)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert purelib != sysconfig.get_path("purelib")  # not the venv of this test
    return python


def test_the_base_distribution_requires_numpy_only(truck_venv: Path) -> None:
    [wheel] = (truck_venv.parents[2] / "wheels").glob("*.whl")
    with zipfile.ZipFile(wheel) as zf:
        [name] = [n for n in zf.namelist() if n.endswith(".dist-info/METADATA")]
        meta = Parser().parsestr(zf.read(name).decode())
    base = [r for r in meta.get_all("Requires-Dist") or [] if "extra ==" not in r]
    assert meta["Name"] == "adt-graybox" and base == ["numpy>=1.26"]
    listed = subprocess.run([str(truck_venv), "-c", "import importlib.metadata as m; print("
                             "sorted(d.metadata['Name'] for d in m.distributions()))"],
                            capture_output=True, text=True, check=True).stdout
    assert listed.strip() == "['adt-graybox', 'numpy']"


@pytest.mark.parametrize("module", ["torch", "scipy", "pydantic", "typer", "fastapi", "mlflow"])
def test_nothing_but_numpy_is_there(truck_venv: Path, module: str) -> None:
    out = subprocess.run([str(truck_venv), "-c", f"import {module}"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 1 and f"No module named '{module}'" in out.stderr


def test_the_whole_truck_side_imports(truck_venv: Path) -> None:
    code = ("import sys, adt, adt.errors, adt.atomic, adt.sideslip, adt.sideslip.adapt, "
            "adt.sideslip.fetch, adt.sideslip.kernel_format, adt.sideslip.lag, "
            "adt.sideslip.runtime; print(sorted({m.split('.')[0] for m in sys.modules} "
            "- set(sys.stdlib_module_names) - {'__main__'}))")
    out = subprocess.run([str(truck_venv), "-c", code], capture_output=True, text=True,
                         check=True, timeout=60).stdout
    assert out.strip() == "['adt', 'numpy']"


def test_the_console_script_names_the_cli_extra(truck_venv: Path) -> None:
    for args in ([], ["train", "--help"]):
        out = subprocess.run([str(truck_venv.parent / "adt"), *args], capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 2 and out.stdout == ""
        assert out.stderr.splitlines() == [
            "adt: the command line needs the cli extra (module 'typer' is not installed): "
            "pip install 'adt-graybox[cli]'"]


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[tuple[LocalRegistry, BackgroundServer]]:
    """A registry with v1 and v2 (production: v2), served with a read token for the truck."""
    local = LocalRegistry(tmp_path / "registry")
    meta = ModelMetadata(method="exact", labels="truth", git_commit=None)
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        n = 25
        arrays = {"support": rng.uniform(-1, 1, (n, 3)) * [0.5, 0.2, 2.0] + [0, 0, 4],
                  "weights": rng.normal(0, 0.05, n), "mean": np.array(0.0),
                  "length_scales": np.ones(3), "signal_variance": np.array(1e-3),
                  "noise_variance": np.array(1e-6), "input_offset": np.array([0, 0, 4.0]),
                  "input_scale": np.array([0.5, 0.2, 2.0]), "var_neg": np.eye(n) * 0.03,
                  "var_pos": np.zeros((0, n)), "box_min": np.array([-0.5, -0.2, 2.0]),
                  "box_max": np.array([0.5, 0.2, 6.0])}
        local.register(encode(arrays, {"sideslip_lag_s": 0.3}), meta)
    local.set_alias("v2", "production")
    server = BackgroundServer(local, TokenStore([TokenEntry(
        name="truck-1", role="read", sha256=hash_token(TRUCK))]))
    yield local, server
    server.stop()


def _load(python: Path, tmp: Path, source: str, cache: Path | None) -> dict[str, object]:
    out = subprocess.run([str(python), "-c", CHILD, "load", source, str(cache or ""), TRUCK,
                          json.dumps(Z)], capture_output=True, text=True, timeout=60, cwd=tmp)
    assert out.returncode == 0, out.stderr[-2000:]
    result: dict[str, object] = json.loads(out.stdout)
    return result


def test_a_numpy_only_truck_loads_a_model(
    truck_venv: Path, fleet: tuple[LocalRegistry, BackgroundServer], tmp_path: Path
) -> None:
    local, server = fleet
    want = SideslipRuntime.from_registry(local, "production")
    # exact: the same numpy files run the same code on the same inputs
    expected = {"version": "v2", "mean": want.mean(Z).tolist(),
                "std": want.predictive_std(Z).tolist(), "third_party": ["adt", "numpy"]}
    site_packages = str(truck_venv.parents[1])

    def check(got: dict[str, object], offline: bool, warned: list[str]) -> None:
        assert {k: got[k] for k in expected} == expected
        assert got["offline"] is offline and got["warnings"] == warned
        assert str(got["adt_file"]).startswith(site_packages)  # the wheel's copy, not src/

    check(_load(truck_venv, tmp_path, str(local.root), None), False, [])  # (i) a folder
    cache = tmp_path / "truck-cache"
    check(_load(truck_venv, tmp_path, server.url, cache), False, [])  # (ii) served
    assert len(list((cache / "objects").glob("??/*"))) == 2  # kernel.npz and kernel.json
    server.stop()
    check(_load(truck_venv, tmp_path, server.url, cache), True,  # (iii) offline, from cache
          ["OfflineModelWarning"])


def test_the_console_script_never_hides_a_missing_module_of_adt(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from adt.cli import _entry

    monkeypatch.setitem(sys.modules, "adt.cli.main", None)  # import raises ModuleNotFoundError
    with pytest.raises(ModuleNotFoundError) as caught:
        _entry.main()
    assert caught.value.name == "adt.cli.main"
