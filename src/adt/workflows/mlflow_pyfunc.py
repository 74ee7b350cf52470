"""The MLflow pyfunc model of an exported adt version (MLflow "models from code").

MLflow copies this file into the model and runs it when the model is loaded, so nothing is
pickled: the model is this class over the numpy runtime, and the kernel files are its
artifacts (``kernel_npz``, ``kernel_json``). The runtime travels with the model as a copy of
``adt.sideslip`` in its ``code`` folder (see :mod:`adt.workflows.mlflow_export`), so this file
imports only mlflow, numpy, pandas and ``adt.sideslip``: the model loads where adt is not
installed.

``predict`` takes a DataFrame with the columns ``phi_rad`` [rad], ``omega_rad_s`` [rad/s] and
``vx_m_s`` [m/s] (any order, the model's signature) and returns one with ``alpha_rad``, the
posterior mean sideslip [rad], and ``alpha_std_rad``, its calibrated std [rad].
"""

from __future__ import annotations

from typing import Any

import mlflow
import numpy as np
import pandas as pd
from mlflow.pyfunc import PythonModel

from adt.sideslip import SideslipRuntime

#: Input columns: articulation angle [rad], its rate [rad/s], front-body speed [m/s].
INPUTS = ("phi_rad", "omega_rad_s", "vx_m_s")
#: Output columns: sideslip mean [rad] and its calibrated std [rad].
OUTPUTS = ("alpha_rad", "alpha_std_rad")


class AdtSideslipModel(PythonModel):
    """alpha = g(phi, omega, vx) of an adt kernel, with the numpy runtime."""

    def load_context(self, context: Any) -> None:
        """Load the runtime from the model's kernel artifacts (format checked, no pickle)."""
        self.runtime = SideslipRuntime.from_files(context.artifacts["kernel_npz"],
                                                  context.artifacts["kernel_json"])

    def predict(self, context: Any, model_input: pd.DataFrame,
                params: dict[str, Any] | None = None) -> pd.DataFrame:
        """alpha [rad] and its calibrated std [rad] of each input row."""
        z = np.ascontiguousarray(model_input[list(INPUTS)].to_numpy(dtype=np.float64))
        return pd.DataFrame({OUTPUTS[0]: self.runtime.mean(z),
                             OUTPUTS[1]: self.runtime.predictive_std(z)},
                            index=model_input.index)


mlflow.models.set_model(AdtSideslipModel())
