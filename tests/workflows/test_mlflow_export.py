"""`adt models export --mlflow` against a real local MLflow (SQLite backend store)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from adt.registry import LocalRegistry, ModelMetadata, ModelVersion
from adt.sideslip import SideslipRuntime
from adt.sideslip.kernel_format import encode
from adt.workflows.mlflow_export import INPUTS, OUTPUTS, describe, export_to_mlflow
from cli_runner import run, run_json

mlflow = pytest.importorskip("mlflow")
pd = pytest.importorskip("pandas")
# one worker builds the module's fixture once under xdist
pytestmark = pytest.mark.xdist_group("mlflow")

SRC = Path(__file__).resolve().parents[2] / "src"
Z = np.array([[0.1, 0.0, 0.4], [-0.2, 0.05, -0.3], [0.6, -0.4, 0.9]])  # (phi, omega, vx)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """One SQLite MLflow store for the module (creating one costs seconds): (folder, URI).
    The tests use model names of their own."""
    root = tmp_path_factory.mktemp("mlflow")
    return root, f"sqlite:///{root / 'mlflow.db'}"


@pytest.fixture(autouse=True)
def _in_store(store: tuple[Path, str], monkeypatch: pytest.MonkeyPatch) -> None:
    """MLflow puts a SQLite store's artifacts in ./mlruns: keep them out of the checkout."""
    monkeypatch.chdir(store[0])


def _kernel(seed: int) -> dict[str, bytes]:
    rng = np.random.default_rng(seed)
    arrays = {"support": rng.uniform(-1, 1, (30, 3)), "weights": rng.normal(0, 0.05, 30),
              "mean": np.array(0.0), "length_scales": np.ones(3),
              "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
              "input_offset": np.zeros(3), "input_scale": np.ones(3), "var_neg": np.eye(30),
              "var_pos": np.zeros((0, 30)), "box_min": -np.ones(3), "box_max": np.ones(3)}
    return encode(arrays, {"sideslip_lag_s": 0.3})


def _registry(tmp_path: Path, n: int = 1) -> LocalRegistry:
    local = LocalRegistry(tmp_path / "registry")
    meta = ModelMetadata(method="exact", labels="truth", git_commit=None, site="pit-3",
                         dataset_ids=["ds-a", "ds-b"], hyperparameters={"noise": 0.001},
                         validation_metrics={"alpha_mae_deg": 0.2})
    for seed in range(3, 3 + n):
        local.register(_kernel(seed), meta)
    return local


def test_non_finite_metrics_are_left_out() -> None:
    """Versions registered before metrics had to be finite may hold a NaN: MLflow gets the
    finite ones only."""
    meta = ModelMetadata(method="exact", labels="truth", git_commit=None,
                         validation_metrics={"alpha_mae_deg": 0.2, "bad": float("nan")})
    version = ModelVersion(number=1, metadata=meta, files={"kernel.npz": "0" * 64},
                           sizes={"kernel.npz": 1})
    assert describe(version, "registry")[1] == {"alpha_mae_deg": 0.2}


def _expected(local: LocalRegistry, ref: str) -> dict[str, list[float]]:
    rt = SideslipRuntime.from_registry(local, ref)
    return {"alpha_rad": rt.mean(Z).tolist(), "alpha_std_rad": rt.predictive_std(Z).tolist()}


def _frame() -> object:
    return pd.DataFrame(Z, columns=list(INPUTS))


@pytest.fixture(scope="module")
def exported(store: tuple[Path, str], tmp_path_factory: pytest.TempPathFactory
             ) -> tuple[LocalRegistry, str, dict[str, Any], list[str]]:
    """v1 (production) exported with `adt models export --json` as pit3-sideslip:
    (registry, tracking URI, the printed JSON, the UserWarnings on the way)."""
    local = _registry(tmp_path_factory.mktemp("export"))
    local.set_alias("v1", "production")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        printed = run_json("models", "export", "production", "--mlflow", store[1], "--name",
                           "pit3-sideslip", "--registry", str(local.root), cwd=store[0])
    user_warnings = [str(w.message)[:80] for w in caught if issubclass(w.category, UserWarning)]
    return local, store[1], printed, user_warnings


def test_export_registers_a_pyfunc_model(
    exported: tuple[LocalRegistry, str, dict[str, Any], list[str]], tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch
) -> None:
    local, uri, out, user_warnings = exported
    version = local.resolve("v1")
    # no signature, no input example, an unsupported type hint: each was a UserWarning
    assert user_warnings == []
    assert out["model"] == "v1"
    assert {k: out["mlflow"][k] for k in ("adt_version", "registered_model", "model_version",
                                          "model_uri", "aliases", "reused")} == {
        "adt_version": "v1", "registered_model": "pit3-sideslip", "model_version": 1,
        "model_uri": "models:/pit3-sideslip/1", "aliases": ["production"], "reused": False}

    client = mlflow.MlflowClient(tracking_uri=uri, registry_uri=uri)
    [registered] = client.search_model_versions("name='pit3-sideslip'")
    assert registered.run_id == out["mlflow"]["run_id"]
    assert registered.tags["adt.sha256.kernel.npz"] == version.files["kernel.npz"]
    assert registered.tags["adt.version"] == "v1"
    assert client.get_model_version("pit3-sideslip", "1").aliases == ["production"]
    mlflow_run = client.get_run(registered.run_id)
    assert mlflow_run.data.tags["adt.dataset_ids"] == "ds-a,ds-b"
    assert mlflow_run.data.tags["adt.sha256.kernel.npz"] == version.files["kernel.npz"]
    assert mlflow_run.data.params["hyper.noise"] == "0.001"
    assert mlflow_run.data.metrics == {"alpha_mae_deg": 0.2}

    mlflow.set_tracking_uri(uri)
    local_model = Path(mlflow.artifacts.download_artifacts(
        "models:/pit3-sideslip/1", dst_path=str(tmp_path / "download")))
    requirements = (local_model / "requirements.txt").read_text().split()
    assert requirements == [f"mlflow=={mlflow.__version__}", "numpy>=1.26", "pandas>=2"]
    info = mlflow.models.get_model_info("models:/pit3-sideslip/1")
    assert info.signature.inputs.input_names() == list(INPUTS)
    assert info.signature.outputs.input_names() == list(OUTPUTS)
    assert (local_model / "input_example.json").exists()
    assert sorted(p.name for p in (local_model / "code" / "adt").iterdir()) == [
        "__init__.py", "atomic.py", "errors.py", "http_transport.py", "lazy.py", "numeric.py",
        "registry", "sideslip"]
    assert sorted(p.name for p in (local_model / "code" / "adt" / "registry").iterdir()) == [
        "__init__.py", "layout.py"]  # the wire format only

    # loading puts the model's code folder (a partial adt) first on sys.path: undone after
    # the test, or processes this worker spawns later import that adt
    monkeypatch.setattr(sys, "path", list(sys.path))
    model = mlflow.pyfunc.load_model("models:/pit3-sideslip@production")
    expected = _expected(local, "v1")
    got = model.predict(_frame())
    assert list(got.columns) == list(OUTPUTS)
    assert {c: got[c].tolist() for c in OUTPUTS} == expected  # the same code: exact
    shuffled = pd.DataFrame(Z[:, ::-1], columns=list(INPUTS)[::-1])  # columns go by name
    assert model.predict(shuffled)["alpha_rad"].tolist() == expected["alpha_rad"]
    as_dict = {c: Z[:, i].tolist() for i, c in enumerate(INPUTS)}
    assert model.predict(as_dict)["alpha_rad"].tolist() == expected["alpha_rad"]
    with pytest.raises(mlflow.exceptions.MlflowException, match=r"missing inputs.*phi_rad"):
        model.predict(pd.DataFrame(Z, columns=["phi", "omega", "vx"]))


# Run by a python where adt cannot be imported: the checkout's src (the only place the editable
# install puts on sys.path, through its .pth line) is taken off sys.path, and a meta-path finder
# refuses any adt module found there in case something puts it back. `import adt` must fail
# before the model loads; after, every adt module must come from the model's own code folder.
NO_ADT = r'''
import importlib.machinery, json, os, sys
src = os.path.realpath(sys.argv[1])
sys.path[:] = [p for p in sys.path if os.path.realpath(p or os.getcwd()) != src]

class RefuseCheckoutAdt:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] != "adt":
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and os.path.realpath(spec.origin or "").startswith(src + os.sep):
            raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
        return None

sys.meta_path.insert(0, RefuseCheckoutAdt())
try:
    import adt
except ModuleNotFoundError as exc:
    before = f"ModuleNotFoundError: {exc}"
else:
    raise SystemExit(f"adt is importable: {adt.__file__}")
import mlflow, mlflow.pyfunc
import pandas as pd
mlflow.set_tracking_uri(sys.argv[2])
model = mlflow.pyfunc.load_model(sys.argv[3])
z = json.loads(sys.argv[4])
got = model.predict(pd.DataFrame(z, columns=["phi_rad", "omega_rad_s", "vx_m_s"]))
try:
    import adt.registry.store  # the registry itself does not travel
    registry = "importable"
except ModuleNotFoundError as exc:
    registry = str(exc)
files = sorted({os.path.realpath(m.__file__) for n, m in sys.modules.items()
                if n.split(".")[0] == "adt"})
print(json.dumps({"before": before, "registry": registry, "adt_files": files,
                  **{c: got[c].tolist() for c in got.columns}}))
'''


def test_the_model_loads_and_predicts_where_adt_cannot_be_imported(
    exported: tuple[LocalRegistry, str, dict[str, Any], list[str]], tmp_path: Path
) -> None:
    local, uri, out, _ = exported
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    child = subprocess.run([sys.executable, "-c", NO_ADT, str(SRC), uri,
                            out["mlflow"]["model_uri"], json.dumps(Z.tolist())],
                           capture_output=True, text=True, timeout=120, cwd=elsewhere, env=env)
    assert child.returncode == 0, child.stderr[-3000:]
    got = json.loads(child.stdout.strip().splitlines()[-1])
    assert got["before"] == "ModuleNotFoundError: No module named 'adt'"
    assert got["registry"] == "No module named 'adt.registry.store'"  # only the runtime travels
    files = got.pop("adt_files")
    assert files and all("/code/adt/" in f and not f.startswith(str(SRC)) for f in files)
    assert {Path(f).name for f in files} >= {"runtime.py", "kernel_format.py", "errors.py"}
    # exact: the same runtime code and numpy on the same C-contiguous inputs
    assert {c: got[c] for c in OUTPUTS} == _expected(local, "v1")


def test_aliases_follow_adt_and_a_reexport_reuses_its_version(
    store: tuple[Path, str], tmp_path: Path
) -> None:
    local = _registry(tmp_path, n=2)
    for alias in ("production", "site-pit-3", "pit.3"):
        local.set_alias("v1", alias)
    uri = store[1]
    client = mlflow.MlflowClient(tracking_uri=uri, registry_uri=uri)

    first = export_to_mlflow(local, "v1", uri, "m")
    assert (first.model_version, first.reused) == (1, False)
    assert first.aliases == ["production", "site-pit-3"]
    assert list(first.aliases_not_set) == ["pit.3"] and "letters, digits" in \
        first.aliases_not_set["pit.3"]
    client.set_registered_model_alias("m", "champion", "1")  # MLflow's own: never touched

    again = export_to_mlflow(local, "production", uri, "m")
    assert (again.model_version, again.reused, again.run_id) == (1, True, first.run_id)
    assert len(client.search_model_versions("name='m'")) == 1

    # adt moves production to v2 before v2 is exported: MLflow's production leaves v1
    local.set_alias("v2", "production")
    moved = export_to_mlflow(local, "v1", uri, "m")
    assert moved.reused and moved.aliases_removed == ["production"]
    assert moved.aliases == ["champion", "site-pit-3"]
    second = export_to_mlflow(local, "v2", uri, "m")
    assert (second.model_version, second.reused, second.aliases) == (2, False, ["production"])
    assert str(client.get_model_version_by_alias("m", "production").version) == "2"
    assert str(client.get_model_version_by_alias("m", "site-pit-3").version) == "1"
    assert len(client.search_model_versions("name='m'")) == 2


def test_export_of_an_unknown_version_is_one_line(
    store: tuple[Path, str], tmp_path: Path
) -> None:
    local = _registry(tmp_path, n=2)  # v1 and v2: a registry there, v3 not in it
    result = run("models", "export", "v3", "--mlflow", store[1], "--registry", str(local.root),
                 expect=2)
    lines = result.stderr.strip().splitlines()
    assert lines == [f"error: no model 'v3' in {local.root} (have v1..v2)"], result.stderr
