"""One MLflow summary run per variant, so that the UI ranks variants, not folds.

A variant's runs are its folds (and repetitions): each tests other textiles, so ranking single
runs by test MSE compares different test sets. A summary run (`summary-<variant>` in the sim
experiment, `summary-<split>-<model>-nec<n>` in the real one; tag `summary = true`) holds the
variant's test force MSE over the textiles its runs tested: each textile's MSE averaged over the
runs that tested it, the mean over textiles with a 95 % percentile-bootstrap interval that
resamples textiles (`verdicts.mean_interval`), the number of textiles and runs, and the mean over
runs. Its tag `summary_of` lists the runs it summarises; a new set of runs gives a new summary
run, and the older one of that name is marked superseded (`mlflow_runs.start_run`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

from elastic_context.tracking import mlflow_runs
from elastic_context.stats.verdicts import mean_interval, per_textile

SUMMARY_TAG = "summary"


@dataclass(frozen=True)
class Group:
    """A variant's runs: its name, the tags its runs share, and (run_id, {textile: test MSE}) per run."""

    name: str
    tags: dict[str, str]
    runs: tuple[tuple[str, dict[str, float]], ...]

    def key(self) -> str:
        return hashlib.sha256(json.dumps(sorted(r for r, _ in self.runs)).encode()).hexdigest()[:16]


def summary_metrics(group: Group) -> dict[str, float]:
    by_textile = per_textile((textile, mse) for _, scores in group.runs for textile, mse in scores.items())
    mean, low, high = mean_interval(by_textile)
    fold_means = [sum(scores.values()) / len(scores) for _, scores in group.runs]
    return {"test/force_mse": mean, "test/force_mse_ci_low": low, "test/force_mse_ci_high": high,
            "test/textiles": float(len(by_textile)), "test/runs": float(len(group.runs)),
            "test/force_mse_run_mean": sum(fold_means) / len(fold_means)}


def log_summary(client, experiment_id: str, group: Group, provenance: dict[str, str]) -> str:
    """The group's current summary run (kept where one with the same runs is FINISHED), its id."""
    name = f"summary-{group.name}"
    existing = client.search_runs([experiment_id], filter_string=(f"tags.`mlflow.runName` = '{name}' and "
                                                                  f"tags.summary_of_key = '{group.key()}'"),
                                  max_results=10)
    current = [r for r in existing if r.info.status == "FINISHED" and r.data.tags.get("superseded") != "true"]
    if current:
        return current[0].info.run_id
    from mlflow.entities import Metric

    tags = {**provenance, **group.tags, SUMMARY_TAG: "true", "summary_of_key": group.key(),
            "summary_of": ";".join(sorted(r for r, _ in group.runs))}
    run = mlflow_runs.start_run(client, experiment_id, name, tags)
    ended = mlflow_runs.now_ms()
    client.log_batch(run.info.run_id, metrics=[Metric(k, v, ended, 0) for k, v in summary_metrics(group).items()])
    client.set_terminated(run.info.run_id, "FINISHED", end_time=ended)
    return run.info.run_id
