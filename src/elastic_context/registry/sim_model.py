"""The MLflow pyfunc model of a train_sim run (an EC-GNN), written as a model from code: MLflow runs
this file to load the model, and `load_context` reads the run's weights (the DVC-tracked .pt,
logged as the artifact `weights`) with the project's own loader, tensors only
(`torch.load(weights_only=True)`), so loading never unpickles. Input and output:
`registry/forecasts.py`. The input is a dict of arrays (positions, actions, grasped nodes, context),
which MLflow's type hints for validation cannot describe: `TypeFromExample` says it is of the logged
example's type and passes it through unchanged, and the signature (read from that example) checks
each array."""

import numpy as np
from mlflow.models import set_model
from mlflow.pyfunc import PythonModel
from mlflow.types.type_hints import TypeFromExample


class SimForceForecast(PythonModel):
    def load_context(self, context):
        from elastic_context.training.sim import load_model

        self.module, payload = load_model(context.artifacts["weights"])
        self.variant = str(payload["variant"])

    def predict(self, context, model_input: TypeFromExample, params: dict | None = None) -> np.ndarray:
        from elastic_context.registry.forecasts import sim_forces

        return sim_forces(self.module, self.variant, model_input)


set_model(SimForceForecast())
