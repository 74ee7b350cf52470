"""The MLflow pyfunc model of an exported adt version (MLflow "models from code").

MLflow copies this file into the model and runs it when the model is loaded, so nothing is
pickled: the model is this class over the numpy runtime, and the kernel files are its
artifacts (``kernel_npz``, ``kernel_json``). ``predict`` takes rows of (phi [rad],
omega [rad/s], vx [m/s]), as an array or a DataFrame with those columns, and returns the
sideslip alpha [rad]. Importing it needs mlflow (``pip install adt[mlflow]``).
"""

from __future__ import annotations

from typing import Any

import mlflow
import numpy as np
from mlflow.pyfunc import PythonModel

#: Column order of a DataFrame input.
COLUMNS = ("phi", "omega", "vx")


class AdtSideslipModel(PythonModel):
    """alpha = g(phi, omega, vx) of an adt kernel, with the numpy runtime."""

    def load_context(self, context: Any) -> None:
        """Load the runtime from the model's kernel artifacts (format checked, no pickle)."""
        from adt.sideslip import SideslipRuntime

        self.runtime = SideslipRuntime.from_files(context.artifacts["kernel_npz"],
                                                  context.artifacts["kernel_json"])

    def predict(self, context: Any, model_input: Any, params: Any = None) -> Any:
        """The posterior mean alpha [rad] of each input row."""
        columns = getattr(model_input, "columns", None)
        if columns is not None and set(COLUMNS) <= set(columns):
            model_input = model_input[list(COLUMNS)]
        z = np.asarray(model_input, dtype=np.float64)
        return self.runtime.mean(z.reshape(-1, 3))


mlflow.models.set_model(AdtSideslipModel())
