"""The depot side without the ``train`` extra: simulate, ingest, validate and evaluate run
where torch is not installed (torch is refused by an import hook in a real subprocess); train
says which extra it needs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cli_runner import run

#: Run first in the fresh interpreter: an import hook that refuses torch.
NO_TORCH = """
import importlib.abc, sys
class _NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError("No module named 'torch'", name="torch")
        return None
sys.meta_path.insert(0, _NoTorch())
try:
    import torch  # noqa: F401
except ModuleNotFoundError:
    pass
else:
    raise SystemExit("the hook did not block torch")
"""


def _adt(*args: str, home: Path, expect: int = 0) -> Any:
    proc = run(*args, "--json", home=home, prelude=NO_TORCH, timeout=300, expect=expect)
    if expect:
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    return proc.json()


def test_simulate_and_ingest_run_without_torch(tmp_path: Path) -> None:
    mcap = tmp_path / "d.mcap"
    sim = _adt("simulate", "--duration", "30", "--out", str(mcap), home=tmp_path)
    assert sim["out"] == str(mcap) and mcap.is_file()
    ing = _adt("ingest", str(mcap), home=tmp_path)
    assert 30 <= ing["rows"] <= 100 * 30 and ing["rejected"] == []  # 30 s at 1 to 100 Hz
    # training needs torch: one line saying which extra installs it, exit 2
    train = _adt("train", "--data", str(ing["id"]), home=tmp_path, expect=2)
    assert train["error"] == ("this command needs the train extra (module 'torch' is not "
                              "installed): pip install 'adt-graybox[train]'")


def test_validate_and_evaluate_score_a_model_without_torch(tmp_path: Path) -> None:
    """Scoring reads the numpy runtime only: a model trained where torch is installed is
    validated open loop and driven closed loop where it is not."""
    mcap = tmp_path / "d.mcap"
    _adt("simulate", "--duration", "30", "--out", str(mcap), home=tmp_path)
    ing = _adt("ingest", str(mcap), home=tmp_path)
    run("train", "--data", str(ing["id"]), "--max-points", "200", home=tmp_path,
        expect=0)  # where torch is installed
    val = _adt("validate", "--model", "v1", "--data", str(ing["id"]), "--adapt",
               "--out", str(tmp_path / "plots"), home=tmp_path)
    assert val["model"] == "v1" and val["rows"] > 0
    assert 0.0 < val["alpha_mae_deg"] < 1.0 and 0.0 < val["adapted_alpha_mae_deg"] < 1.0  # deg
    ev = _adt("evaluate", "--model", "v1", "--controllers", "graybox", "--duration", "3",
              "--out", str(tmp_path / "report"), home=tmp_path)
    graybox: Any = ev["controllers"]["graybox"]  # type: ignore[index]
    assert graybox["diverged"] is False and 0.0 < graybox["lat_err_max_m"] < 0.5
