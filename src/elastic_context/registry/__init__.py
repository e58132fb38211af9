"""Trained runs as MLflow models: each run's weights logged as a LoggedModel a team can load, serve
and register (docs/experiments.md).

- `forecasts`: what a logged model answers, from JSON-shaped input, with the project's own loaders;
- `real_model.py`, `sim_model.py`: the two pyfunc models, written as *models from code*;
- `logged_models`: logging a run's weights as its one LoggedModel, its metrics linked;
- `summaries`: one summary run per variant, its fold mean over the same test textiles;
- `promote`: registering a variant's chosen run under a stable name and moving an alias.
"""
