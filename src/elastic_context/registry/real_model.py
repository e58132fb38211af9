"""The MLflow pyfunc model of a train_real run, written as a model from code: MLflow runs this file
to load the model, and `load_context` reads the run's weights (the DVC-tracked .pt, logged as the
artifact `weights`) with the project's own loader, tensors only (`torch.load(weights_only=True)`),
so loading never unpickles. Input and output: `registry/forecasts.py`. The input's type hint is
MLflow's documented form for a table: it names the input, and the signature (read from the run's own
example) checks its columns."""

import pandas as pd
from mlflow.models import set_model
from mlflow.pyfunc import PythonModel


class RealForceForecast(PythonModel):
    def load_context(self, context):
        from elastic_context.training.real import load_model

        self.forecaster, _ = load_model(context.artifacts["weights"])

    def predict(self, context, model_input: pd.DataFrame, params: dict | None = None) -> pd.DataFrame:
        from elastic_context.registry.forecasts import real_forces

        return real_forces(self.forecaster, model_input)


set_model(RealForceForecast())
