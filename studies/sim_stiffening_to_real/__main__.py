"""Sim-to-real from textiles that stiffen: the real-world force models trained on the crimped
cloths' stretches (profiles/stiffening.yaml) against the same models trained on today's linear
cloths and on real textiles, on the 16 real knits (README.md: the question, the rule, the verdict).

    python -m studies.sim_stiffening_to_real record --dataset stiffening|linear   # after that experiment's sim_to_real stage
    python -m studies.sim_stiffening_to_real                                      # the verdict and the write-up

`record` keeps reports/sim_to_real.json's per-textile scores on the real textiles (each model and
n_EC, trained on the simulated textiles, and trained on real ones) in records.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from elastic_context.io import write_json_atomic, write_text_atomic
from elastic_context.reports.words import test_word
from elastic_context.stats.verdicts import EQUIVALENT, BETTER, compare_family, geometric_ratio_interval
from studies.tasks import StudyError, main_guard

HERE = Path(__file__).resolve().parent
RECORDS = HERE / "records.json"
ALPHA, MARGIN = 0.05, 1.25  # the project's verdicts (params.yaml verdicts:), fixed before these runs
MODELS = ("mlp", "ec_curve")
PROVENANCE = "the sampling range was stated knowing studies/sim_stiffening's fits of all 16 real knits"


def record(report: Path) -> dict:
    if not report.is_file():
        raise StudyError(f"{report}: missing; run the experiment's sim_to_real stage first (README.md)")
    real = json.loads(report.read_text())["scores"]["real"]
    return {"sim_trained": real["sim_trained"], "real_trained": real["real_trained"]}


def verdicts(records: dict) -> dict:
    """The rule's families (README.md), on the 16 real textiles, one family per model and question."""
    crimp, linear, real = (records["stiffening"]["sim_trained"], records["linear"]["sim_trained"],
                           records["stiffening"]["real_trained"])
    out = {}
    for model in MODELS:
        n_ecs = sorted(crimp[model], key=int)
        out[model] = {
            "crimp_vs_linear": compare_family({n: (crimp[model][n], linear[model][n]) for n in n_ecs}, ALPHA, MARGIN),
            "crimp_vs_real": compare_family({n: (crimp[model][n], real[model][n]) for n in n_ecs}, ALPHA, MARGIN),
            "linear_vs_real": compare_family({n: (linear[model][n], real[model][n]) for n in n_ecs}, ALPHA, MARGIN),
            "gaps": {n: {"crimp_over_real": geometric_ratio_interval(crimp[model][n], real[model][n]),
                         "linear_over_real": geometric_ratio_interval(linear[model][n], real[model][n])}
                     for n in n_ecs}}
    mlp = out["mlp"]
    out["goal"] = {
        "equivalent_to_real_at_2_5": all(mlp["crimp_vs_real"][n].kind == EQUIVALENT for n in ("2", "3", "4", "5")),
        "better_than_linear_at_1_5": all(mlp["crimp_vs_linear"][n].kind == BETTER for n in ("1", "2", "3", "4", "5"))}
    return out


def markdown(outcome: dict) -> str:
    goal = outcome["goal"]
    met = goal["equivalent_to_real_at_2_5"] and goal["better_than_linear_at_1_5"]
    lines = ["# Sim-to-real from textiles that stiffen — `python -m studies.sim_stiffening_to_real`", "",
             f"**The goal: {'met' if met else 'not met'}.** The paper's MLP trained on the crimped cloths is "
             + ("" if goal["equivalent_to_real_at_2_5"] else "not ") + "shown equivalent (TOST, 1.25×) to itself "
             "trained on real textiles at every n_EC 2–5, and " + ("" if goal["better_than_linear_at_1_5"] else "not ")
             + "shown better than itself trained on today's linear cloths at every n_EC 1–5. "
             f"Every row: {PROVENANCE}.", ""]
    for model in MODELS:
        result = outcome[model]
        lines += [f"## {model}", "", "| n_EC | crimp-trained / real-trained | linear-trained / real-trained | "
                  "crimp-trained vs linear-trained | crimp-trained vs real-trained |", "|---:|---|---|---|---|"]
        for n, gap in result["gaps"].items():
            cells = []
            for key in ("crimp_over_real", "linear_over_real"):
                ratio, low, high = gap[key]
                cells.append(f"{ratio:.2f}× ({low:.2f}–{high:.2f})")
            for key in ("crimp_vs_linear", "crimp_vs_real"):
                v = result[key][n]
                cells.append(f"{test_word(v)} {v.evidence()}")
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", nargs="?", choices=["record", "verdict"], default="verdict")
    parser.add_argument("--dataset", choices=["stiffening", "linear"])
    parser.add_argument("--report", type=Path, default=Path("reports/sim_to_real.json"))
    args = parser.parse_args()
    records = json.loads(RECORDS.read_text()) if RECORDS.is_file() else {}
    if args.action == "record":
        if not args.dataset:
            raise StudyError("record: --dataset stiffening or linear")
        records[args.dataset] = record(args.report)
        write_json_atomic(RECORDS, records)
        print(f"sim_stiffening_to_real: {args.dataset} recorded")
        return 0
    missing = [name for name in ("stiffening", "linear") if name not in records]
    if missing:
        raise StudyError(f"{RECORDS}: no {' or '.join(missing)} records yet (README.md: Rerun)")
    outcome = verdicts(records)
    write_text_atomic(HERE / "sim_stiffening_to_real.md", markdown(outcome))
    print(json.dumps(outcome["goal"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("sim_stiffening_to_real", main))
