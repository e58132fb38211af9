"""A study's findings as the front page shows them, beside the pipeline's ("beyond the paper" rows).

A study whose verdict the glance carries writes `findings.json` beside its write-up: its families of
comparisons over n_EC (each one's verdicts and ratio intervals, in the report JSONs' format), which of
them the glance shows, and the provenance of the runs behind them (profile,
commit, machine and date, taken when the study's `record` read the runs). params.yaml's
`report.findings` names the files the report stage reads (reports/glance.findings_rows).

Each shown family also has its lines in the write-up, `| label | n_EC | ratio (95 %) | test | word |`,
so that the front page, index.html and the study state one word for one result.
"""

from __future__ import annotations

from pathlib import Path

from elastic_context.io import write_json_atomic
from elastic_context.reports.words import test_word
from elastic_context.stats.verdicts import as_json, compare_family, geometric_ratio_interval
from elastic_context.tracking import machine, mlflow_runs


def provenance(profile: str) -> dict:
    """The runs a study's `record` just read: the workspace's profile, its commit and date, this machine's CPU."""
    return {"profile": profile, "commit": mlflow_runs.git_commit()[:7], "date": mlflow_runs.git_commit_date(),
            "cpu": machine.cpu_description()}


def family(pairs: dict, finding: str, label: str, alpha: float, margin: float | None, direction: str) -> dict:
    """One family over n_EC ({n_ec: (first's error per textile, second's)}): Holm's verdicts and each
    n_EC's geometric-mean ratio with its bootstrap interval over the textiles. `finding` is the glance
    row's text, `label` names the comparison in the tables, `direction` (reports/words) is what the
    ratio is read against."""
    return {"finding": finding, "label": label, "direction": direction,
            "verdicts": compare_family(pairs, alpha, margin),
            "intervals": {n: geometric_ratio_interval(*pair) for n, pair in pairs.items()}}


def runs_line(provenance_by_dataset: dict[str, dict]) -> str:
    """Where the runs behind a finding come from, in a phrase: profiles, commits, machines and dates."""
    records = list(provenance_by_dataset.values())

    def distinct(key: str) -> str:
        return " and ".join(dict.fromkeys(f"`{r[key]}`" if key in ("profile", "commit") else r[key] for r in records))

    plural = "s" if len({r["profile"] for r in records}) > 1 else ""
    return f"profile{plural} {distinct('profile')}, commit {distinct('commit')}, {distinct('cpu')}, {distinct('date')}"


def table_lines(families: dict, shown: list[str]) -> list[str]:
    """The write-up's table of the shown families: a line per n_EC, its word last."""
    lines = ["| comparison | n_EC | ratio (95 %) | test | word |", "|---|---:|---|---|---|"]
    for name in shown:
        result = families[name]
        for n, verdict in result["verdicts"].items():
            ratio, low, high = result["intervals"][n]
            lines.append(f"| {result['label']} | {n} | {ratio:.2f}× ({low:.2f}–{high:.2f}) | {verdict.evidence()} | "
                         f"{test_word(verdict)} |")
    return lines


def write(path: Path, families: dict, shown: list[str], provenance_by_dataset: dict[str, dict], write_up: str) -> None:
    """`findings.json` (module docstring): `write_up` is the study's write-up, relative to the repository root."""
    missing = [name for name in shown if name not in families]
    if missing:
        raise KeyError(f"{path}: shown families {missing} were not computed")
    write_json_atomic(path, as_json({"families": families, "shown": shown,
                                     "provenance": provenance_by_dataset, "runs": runs_line(provenance_by_dataset),
                                     "write_up": write_up}))
