"""Registering a variant's chosen run under a stable name and pointing an alias at it (docs/experiments.md).

A user picks the *variant* (sim: `ec1`; real: split, model and n_EC), by its summary run
(`summaries`): its test MSE over all the textiles its folds tested. Which of the variant's runs
is then registered follows a rule fixed here, never a test score, since each fold tests other
textiles and its test score is a reported number, not a selection one:

- sim: the run with the lowest validation score, the metric its weights were selected on
  (`val/rollout_force_mse` or `val/loss`, the run's `selection` param), on its validation textiles;
- real: the runs have no validation split, so the first fold, the lowest seed (or the `seed` asked for).

The run's LoggedModel becomes a version of `elastic-context-sim-<variant>` or
`elastic-context-real-<split>-<model>-nec<n>` (one version per model: promoting the same model
again reuses its version), and the alias (`champion` by default) moves to it; older versions stay.
Nothing here runs unless asked: `make repro` registers nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

from elastic_context.errors import DataError
from elastic_context.registry.logged_models import models_of

PREFIX = "elastic-context"
SIM_SELECTION = {"rollout": "val/rollout_force_mse", "one_step": "val/loss"}


@dataclass(frozen=True)
class Variant:
    """What a user promotes: a family (`sim` or `real`) and the tags its runs carry."""

    family: str
    tags: dict[str, str]

    @property
    def experiment(self) -> str:
        from elastic_context.tracking.mlflow_runs import STAGE_EXPERIMENTS

        return STAGE_EXPERIMENTS["train_sim" if self.family == "sim" else "train_real"]

    @property
    def group(self) -> str:
        t = self.tags
        return t["variant"] if self.family == "sim" else f"{t['split']}-{t['model']}-nec{t['n_ec']}"

    @property
    def registered_name(self) -> str:
        return f"{PREFIX}-{self.family}-{self.group}"

    def describe(self) -> str:
        return self.group if self.family == "sim" else f"{self.tags['split']} {self.tags['model']} n_EC {self.tags['n_ec']}"


@dataclass(frozen=True)
class Choice:
    variant: Variant
    run: object  # mlflow Run
    model: object  # LoggedModel
    rule: str
    reason: str
    summary: dict[str, float]  # the variant's summary run's metrics
    summary_run_id: str


def current_runs(client, experiment_id: str, dvc_exp: str | None) -> list:
    """The experiment's FINISHED, current training runs of the workspace's `dvc repro` (or of DVC
    experiment `dvc_exp`), summary runs left out."""
    runs = client.search_runs([experiment_id], filter_string="tags.superseded = 'false' and attributes.status = 'FINISHED'",
                              max_results=50_000)
    return [r for r in runs if r.data.tags.get("dvc_exp_name", "") == (dvc_exp or "")]


def _existing(runs, family: str) -> str:
    keys = ("variant",) if family == "sim" else ("split", "model", "n_ec")
    found = sorted({tuple(r.data.tags.get(k, "?") for k in keys) for r in runs if r.data.tags.get("summary") != "true"},
                   key=lambda t: tuple((len(v), v) for v in t))
    if not found:
        return "none: train and log them first (dvc repro)"
    if family == "sim":
        return ", ".join(t[0] for t in found)
    by_model: dict[tuple[str, str], list[str]] = {}
    for split, model, n in found:
        by_model.setdefault((split, model), []).append(n)
    return "; ".join(f"{split} {model} n_EC {', '.join(ns)}" for (split, model), ns in by_model.items())


def choose(client, variant: Variant, dvc_exp: str | None = None, seed: int | None = None) -> Choice:
    """The run to register for `variant` by the rule (module docstring); DataError naming what
    exists when the variant has no runs."""
    experiment = client.get_experiment_by_name(variant.experiment)
    if experiment is None:
        raise DataError(f"no MLflow experiment {variant.experiment} in this store: train first (dvc repro)")
    runs = current_runs(client, experiment.experiment_id, dvc_exp)
    training = [r for r in runs if r.data.tags.get("summary") != "true"]
    mine = [r for r in training if all(r.data.tags.get(k) == v for k, v in variant.tags.items())]
    summary = [r for r in runs if r.data.tags.get("summary") == "true" and r.info.run_name == f"summary-{variant.group}"]
    if not mine:
        raise DataError(f"{variant.family} {variant.describe()}: no current run; those with runs: {_existing(training, variant.family)}")
    if not summary:
        raise DataError(f"{variant.family} {variant.describe()}: no summary run; log them: dvc repro log_models")
    by_seed = sorted(mine, key=lambda r: int(r.data.tags.get("seed", 0)))
    if variant.family == "sim":
        scored = []
        for run in by_seed:
            metric = SIM_SELECTION.get(run.data.params.get("selection", "rollout"), SIM_SELECTION["rollout"])
            history = [m.value for m in client.get_metric_history(run.info.run_id, metric)]
            if history:
                scored.append((min(history), run, metric))
        if not scored:
            raise DataError(f"sim {variant.group}: its runs hold no validation history ({', '.join(SIM_SELECTION.values())})")
        score, chosen, metric = min(scored, key=lambda s: s[0])
        rule = (f"the run with the lowest validation score ({metric}, the metric its weights were selected on); "
                "test scores are not compared, since each fold tests other textiles")
        reason = f"{metric} {score:.4g} (the others: " + ", ".join(
            f"seed {r.data.tags.get('seed')} {s:.4g}" for s, r, _ in scored if r is not chosen) + ")"
    else:
        seeds = [int(r.data.tags["seed"]) for r in by_seed]
        if seed is not None and seed not in seeds:
            raise DataError(f"real {variant.describe()}: no run of seed {seed}; its seeds: {', '.join(map(str, seeds))}")
        chosen = by_seed[seeds.index(seed)] if seed is not None else by_seed[0]
        rule = ("the seed asked for" if seed is not None else
                "the first fold (lowest seed): these runs have no validation split, and each fold tests other textiles")
        reason = f"seed {chosen.data.tags['seed']} of seeds {', '.join(map(str, seeds))}"
    model = _model_of(client, chosen)
    return Choice(variant, chosen, model, rule, reason, dict(summary[0].data.metrics), summary[0].info.run_id)


def _model_of(client, run):
    """The run's one READY LoggedModel; DataError where it has none (or several)."""
    from mlflow.entities import LoggedModelStatus

    ready = [m for m in models_of(client, run) if m.status == LoggedModelStatus.READY]
    if len(ready) != 1:
        raise DataError(f"run {run.info.run_name} ({run.info.run_id}) has {len(ready)} READY logged models, not one: "
                        "log them: dvc repro log_models")
    return ready[0]


def register(client, choice: Choice, alias: str) -> object:
    """The model's version under the variant's registered name (created where missing), with
    `alias` moved to it; the ModelVersion."""
    from mlflow.exceptions import MlflowException

    name = choice.variant.registered_name
    try:
        client.get_registered_model(name)
    except MlflowException:
        client.create_registered_model(name, description=f"elastic-context {choice.variant.family} "
                                                         f"{choice.variant.describe()}: force forecasts (docs/experiments.md)")
    source = f"models:/{choice.model.model_id}"
    versions = [v for v in client.search_model_versions(f"name = '{name}'") if v.source == source]
    version = versions[0] if versions else client.create_model_version(
        name, source, run_id=choice.run.info.run_id, model_id=choice.model.model_id,
        tags={"rule": choice.rule, "run_name": choice.run.info.run_name, **{k: v for k, v in choice.model.tags.items()
                                                                            if k in ("weights", "weights_md5", "git_commit")}})
    client.set_registered_model_alias(name, alias, version.version)
    return version


def aliases_of(client, name: str) -> dict[str, str]:
    """{alias: version} of a registered model; DataError naming the registered models when it does not exist."""
    from mlflow.exceptions import MlflowException

    try:
        return dict(client.get_registered_model(name).aliases)
    except MlflowException:
        names = sorted(m.name for m in client.search_registered_models(max_results=1000))
        raise DataError(f"no registered model {name!r}; registered: {', '.join(names) or 'none (elastic-context promote)'}") from None


def resolve(client, uri: str) -> str:
    """`models:/<name>@<alias>` checked before loading: DataError saying which aliases exist when
    this one is not set (other URIs pass unchanged)."""
    if uri.startswith("models:/") and "@" in uri:
        name, alias = uri.removeprefix("models:/").split("@", 1)
        aliases = aliases_of(client, name)
        if alias not in aliases:
            listed = ", ".join(f"{a} (version {v})" for a, v in sorted(aliases.items())) or "none"
            raise DataError(f"{uri}: alias {alias!r} is not set on {name}; its aliases: {listed}")
    return uri
