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

from elastic_context.config import load_params
from elastic_context.io import write_json_atomic, write_text_atomic
from elastic_context.reports.words import HIGHER, LOWER
from elastic_context.stats.verdicts import BETTER, EQUIVALENT
from studies import findings
from studies.tasks import StudyError, main_guard

HERE = Path(__file__).resolve().parent
RECORDS, FINDINGS = HERE / "records.json", HERE / "findings.json"
WRITE_UP = "studies/sim_stiffening_to_real/sim_stiffening_to_real.md"
PARAMS = Path("params.yaml")  # the workspace's: the profile its experiment ran
ALPHA, MARGIN = 0.05, 1.25  # the project's verdicts (params.yaml verdicts:), fixed before these runs
MODELS = ("mlp", "ec_curve")
PROVENANCE = "the sampling range was stated knowing studies/sim_stiffening's fits of all 16 real knits"


def record(report: Path) -> dict:
    if not report.is_file():
        raise StudyError(f"{report}: missing; run the experiment's sim_to_real stage first (README.md)")
    real = json.loads(report.read_text())["scores"]["real"]
    return {"sim_trained": real["sim_trained"], "real_trained": real["real_trained"],
            "provenance": findings.provenance(load_params(PARAMS).report.profile)}


COMPARISONS = {  # name: (first, second, the label's words)
    "crimp_vs_real": ("crimp", "real", "trained on crimped cloths vs on real knits"),
    "crimp_vs_linear": ("crimp", "linear", "trained on crimped vs on today's linear cloths"),
    "linear_vs_real": ("linear", "real", "trained on today's linear cloths vs on real knits"),
}
SHOWN = ["mlp/crimp_vs_real", "mlp/crimp_vs_linear", "ec_curve/crimp_vs_linear"]
NAMES = {"mlp": ("paper MLP", "the paper's MLP"), "ec_curve": ("EC curve", "the EC-curve model")}
TRAINED = {"crimp": "trained on the crimped cloths", "linear": "trained on today's linear cloths",
           "real": "trained on real knits"}


def families(records: dict) -> dict:
    """Per model and comparison (COMPARISONS), one family over n_EC 0–5 on the 16 real textiles
    (studies/findings.py), each model's MSE on a knit as reports/sim_to_real.json holds it."""
    scores = {"crimp": records["stiffening"]["sim_trained"], "linear": records["linear"]["sim_trained"],
              "real": records["stiffening"]["real_trained"]}
    out = {}
    for model in MODELS:
        n_ecs = sorted(scores["crimp"][model], key=int)
        short, long = NAMES[model]
        for name, (first, second, label) in COMPARISONS.items():
            out[f"{model}/{name}"] = findings.family(
                {int(n): (scores[first][model][n], scores[second][model][n]) for n in n_ecs},
                f"Sim-to-real from textiles that stiffen, {long}: its MSE on the unseen real knits, {TRAINED[first]} "
                f"over {TRAINED[second]}, the crimp range stated knowing the 16 knits' fits",
                f"{short}: {label}, tested on real knits", ALPHA, MARGIN, HIGHER if second == "real" else LOWER)
    return out


def goal(shown: dict) -> dict:
    """The issue's goal for the paper's MLP (README.md)."""
    to_real, to_linear = shown["mlp/crimp_vs_real"]["verdicts"], shown["mlp/crimp_vs_linear"]["verdicts"]
    return {"equivalent_to_real_at_2_5": all(to_real[n].kind == EQUIVALENT for n in (2, 3, 4, 5)),
            "better_than_linear_at_1_5": all(to_linear[n].kind == BETTER for n in (1, 2, 3, 4, 5))}


def markdown(records: dict, shown: dict) -> str:
    reached = goal(shown)
    met = reached["equivalent_to_real_at_2_5"] and reached["better_than_linear_at_1_5"]
    runs = findings.runs_line({d: records[d]["provenance"] for d in ("stiffening", "linear")})
    lines = ["# Sim-to-real from textiles that stiffen — `python -m studies.sim_stiffening_to_real`", "",
             f"**The goal: {'met' if met else 'not met'}.** The paper's MLP trained on the crimped cloths is "
             + ("" if reached["equivalent_to_real_at_2_5"] else "not ") + "shown equivalent (TOST, 1.25×) to itself "
             "trained on real textiles at every n_EC 2–5, and " + ("" if reached["better_than_linear_at_1_5"] else "not ")
             + "shown better than itself trained on today's linear cloths at every n_EC 1–5. "
             f"Every row: {PROVENANCE}. Runs: {runs}.", "",
             "Each model's force MSE on a real knit, the geometric-mean ratio over the 16 knits (95 % bootstrap "
             "interval over the knits) and the test, one family per model and comparison (Holm over n_EC 0–5). The "
             "front page's rows first, then the rest:", "",
             *findings.table_lines(shown, SHOWN + [name for name in shown if name not in SHOWN])]
    return "\n".join(lines) + "\n"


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
    shown = families(records)
    write_text_atomic(HERE / "sim_stiffening_to_real.md", markdown(records, shown))
    findings.write(FINDINGS, shown, SHOWN, {d: records[d]["provenance"] for d in ("stiffening", "linear")},
                   WRITE_UP)
    print(json.dumps(goal(shown)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("sim_stiffening_to_real", main))
