"""MLflow tracking of the project's runs (mlflow_runs) and the machine each was made on (machine)."""
