"""`adt models export --mlflow` against a real local MLflow (SQLite backend store)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from adt.cli.models import models_app
from adt.registry import LocalRegistry, ModelMetadata
from adt.sideslip import SideslipRuntime
from adt.sideslip.kernel_format import encode

mlflow = pytest.importorskip("mlflow")


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """MLflow puts a SQLite store's artifacts in ./mlruns: keep them out of the checkout."""
    monkeypatch.chdir(tmp_path)


def test_export_registers_a_pyfunc_model(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    arrays = {"support": rng.uniform(-1, 1, (30, 3)), "weights": rng.normal(0, 0.05, 30),
              "mean": np.array(0.0), "length_scales": np.ones(3),
              "signal_variance": np.array(1.0), "noise_variance": np.array(1e-3),
              "input_offset": np.zeros(3), "input_scale": np.ones(3), "var_neg": np.eye(30),
              "var_pos": np.zeros((0, 30)), "box_min": -np.ones(3), "box_max": np.ones(3)}
    local = LocalRegistry(tmp_path / "registry")
    meta = ModelMetadata(method="exact", labels="truth", git_commit=None, site="pit-3",
                         dataset_ids=["ds-a", "ds-b"], hyperparameters={"noise": 0.001},
                         validation_metrics={"alpha_mae_deg": 0.2, "bad": float("nan")})
    version = local.register(encode(arrays, {"sideslip_lag_s": 0.3}), meta)
    local.set_alias("v1", "production")
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    result = CliRunner().invoke(models_app, ["export", "production", "--mlflow", uri,
                                             "--name", "pit3-sideslip", "--json",
                                             "--registry", str(local.root)])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["model"] == "v1" and out["mlflow"]["model_uri"] == "models:/pit3-sideslip/1"

    client = mlflow.MlflowClient(tracking_uri=uri, registry_uri=uri)
    [registered] = client.search_model_versions("name='pit3-sideslip'")
    run = client.get_run(registered.run_id)
    assert run.data.tags["adt.dataset_ids"] == "ds-a,ds-b"
    assert run.data.tags["adt.sha256.kernel.npz"] == version.files["kernel.npz"]
    assert run.data.params["hyper.noise"] == "0.001"
    assert run.data.metrics == {"alpha_mae_deg": 0.2}

    mlflow.set_tracking_uri(uri)
    model = mlflow.pyfunc.load_model("models:/pit3-sideslip/1")
    z = np.array([[0.1, 0.0, 4.0], [-0.2, 0.05, 3.0]])
    expected = SideslipRuntime.from_registry(local, "v1").mean(z)
    np.testing.assert_allclose(np.asarray(model.predict(z)), expected, rtol=0, atol=0)
    import pandas as pd

    frame = pd.DataFrame(z[:, ::-1], columns=["vx", "omega", "phi"])
    np.testing.assert_allclose(np.asarray(model.predict(frame)), expected, rtol=0, atol=0)


def test_export_of_an_unknown_version_is_one_line(tmp_path: Path) -> None:
    local = LocalRegistry(tmp_path / "registry")
    result = CliRunner().invoke(models_app, ["export", "v3", "--mlflow",
                                             f"sqlite:///{tmp_path / 'm.db'}",
                                             "--registry", str(local.root)])
    assert result.exit_code != 0 and "no model" in str(result.exception)
