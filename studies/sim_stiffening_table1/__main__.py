"""Table I across n_EC on textiles that stiffen, beside the same rows on today's linear textiles:
does a longer Elastic Context (ec2, ec5) beat ec1 where the textiles stiffen, and not where they do
not (README.md: the question, the rule and the verdict)?

    python -m studies.sim_stiffening_table1 record --dataset stiffening|linear   # after that experiment ran
    python -m studies.sim_stiffening_table1                                      # the verdict and the write-up

`record` reads the workspace's outputs of the experiment just run (results/train_sim/, the episodes
in data/sim/episodes/) and keeps what the verdict needs in records.json: each variant's rollout
force MSE per test textile and seed, and each textile's crimp, damping, EC and task strain.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from elastic_context.config import load_params
from elastic_context.io import write_json_atomic, write_text_atomic
from elastic_context.reports.words import test_word
from elastic_context.sim import storage
from elastic_context.reports.words import LOWER
from elastic_context.stats.verdicts import compare, per_textile
from studies import findings
from studies.tasks import StudyError, main_guard

HERE = Path(__file__).resolve().parent
RECORDS, FINDINGS = HERE / "records.json", HERE / "findings.json"
WRITE_UP = "studies/sim_stiffening_table1/sim_stiffening_table1.md"
PARAMS = Path("params.yaml")  # the workspace's: the profile its experiment ran
VARIANTS = ("baseline", "oracle", "ec1", "ec2", "ec5")
LONGER = ("ec2", "ec5")
ALPHA, MARGIN = 0.05, 1.25  # the project's verdicts (params.yaml verdicts:), fixed before these runs


def record(dataset: str, results: Path, episodes: Path, seeds: list[int]) -> dict:
    """One experiment's rows: {variant: {seed: {k: force MSE}}} and {k: the textile's facts}."""
    runs = {}
    for variant in VARIANTS:
        runs[variant] = {}
        for seed in seeds:
            path = results / variant / f"{seed}.json"
            if not path.is_file():
                raise StudyError(f"{path}: missing; run the {dataset} experiment first (README.md)")
            detail = json.loads(path.read_text())
            runs[variant][str(seed)] = {k: v["force_mse"] for k, v in detail["per_textile"].items()}
    textiles = {}
    for path in sorted(episodes.glob("k*.h5"), key=lambda p: float(p.stem[1:])):
        episode = storage.read_episode(path)
        textiles[f"{episode.k:g}"] = {"crimp": episode.crimp, "damping": episode.damping,
                                      "task_strain": None if np.isnan(episode.task_strain) else episode.task_strain,
                                      "ec5_pa": [float(e) for e in episode.ec[5]]}
    if not textiles:
        raise StudyError(f"{episodes}: no episodes")
    return {"runs": runs, "textiles": textiles, "provenance": findings.provenance(load_params(PARAMS).report.profile)}


def record_knits(dataset: Path) -> dict:
    """The real knits' EC at n_EC 5 (each textile's context, its first trial): the shape to compare with."""
    from elastic_context.data.real_dataset import read_dataset

    textiles, _ = read_dataset(dataset)
    return {"textiles": {t.sample_id: {"ec5_pa": [float(e) for e in t.trials[0].ec[5]]} for t in textiles}}


def errors(runs: dict, variant: str) -> dict[str, float]:
    """{k: the variant's force MSE averaged over the seeds that tested that textile}."""
    return per_textile((k, mse) for by_k in runs[variant].values() for k, mse in by_k.items())


def verdicts(records: dict) -> dict:
    """ec1 against the baseline and the oracle on each dataset, as Table I's rule (README.md)."""
    out = {}
    for dataset in ("stiffening", "linear"):
        runs = records[dataset]["runs"]
        out[dataset] = {
            "ec1_vs_baseline": compare(errors(runs, "ec1"), errors(runs, "baseline"), ALPHA, MARGIN),
            "ec1_vs_oracle": compare(errors(runs, "ec1"), errors(runs, "oracle"), ALPHA, MARGIN),
        }
    return out


def effect_ratios(runs: dict, variant: str) -> dict[str, float]:
    """{k: MSE of `variant` / MSE of ec1}: below 1 where the longer context forecast better."""
    longer, ec1 = errors(runs, variant), errors(runs, "ec1")
    return {k: longer[k] / ec1[k] for k in sorted(set(longer) & set(ec1))}


def families(records: dict) -> dict:
    """The families the glance shows (studies/findings.py), by n_EC: ec2 and ec5 against ec1 on each
    dataset, and the difference of effects, paired by k (both datasets hold the same k grid): ec_n/ec1
    on the stiffening textile over ec_n/ec1 on the linear one, below 1 where the longer context helps
    more where the textiles stiffen (signed-rank on its log, Holm over n_EC 2 and 5, no margin)."""
    out = {}
    for dataset, finding, label in (
            ("stiffening", "Simulated textiles that stiffen (crimped cloths): the EC-GNN's force error at n_EC 2 and 5 "
             "over ec1's (Table I across n_EC)", "crimped cloths: ec_n vs ec1"),
            ("linear", "Today's linear simulated textiles, in the same run: the EC-GNN's force error at n_EC 2 and 5 "
             "over ec1's", "linear cloths, same run: ec_n vs ec1")):
        runs = records[dataset]["runs"]
        out[f"{dataset}/longer_vs_ec1"] = findings.family(
            {int(v[2:]): (errors(runs, v), errors(runs, "ec1")) for v in LONGER}, finding, label, ALPHA, MARGIN, LOWER)
    out["contrast"] = findings.family(
        {int(v[2:]): (effect_ratios(records["stiffening"]["runs"], v), effect_ratios(records["linear"]["runs"], v))
         for v in LONGER}, "Does a longer EC help more where textiles stiffen: ec_n/ec1 on a crimped cloth over "
        "ec_n/ec1 on the linear cloth of the same k (a difference of effects)",
        "ec_n/ec1: crimped over linear, paired by k", ALPHA, None, LOWER)
    return out


SHOWN = ["stiffening/longer_vs_ec1", "linear/longer_vs_ec1", "contrast"]


def ec_shape(records: dict, dataset: str) -> dict:
    """How the datasets' EC rise: e_5/e_1 per textile, and how many rise strictly (e_1 < … < e_5)."""
    ratios, rising, past = [], 0, 0
    for facts in records[dataset]["textiles"].values():
        e = np.asarray(facts["ec5_pa"])
        ratios.append(float(e[-1] / e[0]))
        rising += bool(np.all(np.diff(e) > 0))
        past += facts.get("crimp", 0) > 0 and facts.get("task_strain") is not None and facts["task_strain"] > facts["crimp"]
    return {"textiles": len(ratios), "rising": rising, "median_last_over_first": float(np.median(ratios)),
            "min_last_over_first": float(min(ratios)), "max_last_over_first": float(max(ratios)),
            "task_past_the_crimp": int(past)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", nargs="?", choices=["record", "verdict"], default="verdict")
    parser.add_argument("--dataset", choices=["stiffening", "linear", "knits"])
    parser.add_argument("--real", type=Path, default=Path("data/real/dataset.h5"), help="the knits' dataset (for --dataset knits)")
    parser.add_argument("--results", type=Path, default=Path("results/train_sim"))
    parser.add_argument("--episodes", type=Path, default=Path("data/sim/episodes"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    args = parser.parse_args()
    records = json.loads(RECORDS.read_text()) if RECORDS.is_file() else {}
    if args.action == "record":
        if not args.dataset:
            raise StudyError("record: --dataset stiffening or linear")
        records[args.dataset] = (record_knits(args.real) if args.dataset == "knits"
                                 else record(args.dataset, args.results, args.episodes, args.seeds))
        write_json_atomic(RECORDS, records)
        print(f"sim_stiffening_table1: {args.dataset} recorded ({len(records[args.dataset]['textiles'])} textiles)")
        return 0
    missing = [name for name in ("stiffening", "linear", "knits") if name not in records]
    if missing:
        raise StudyError(f"{RECORDS}: no {' or '.join(missing)} records yet (README.md: Rerun)")
    outcome, shown = verdicts(records), families(records)
    shapes = {dataset: ec_shape(records, dataset) for dataset in ("stiffening", "linear", "knits")}
    write_text_atomic(HERE / "sim_stiffening_table1.md", markdown(records, outcome, shown, shapes))
    findings.write(FINDINGS, shown, SHOWN, {d: records[d]["provenance"] for d in ("stiffening", "linear")},
                   WRITE_UP)
    print(json.dumps({name: {n: test_word(v) for n, v in shown[name]["verdicts"].items()} for name in SHOWN}))
    return 0


def cell(verdict) -> str:
    """A comparison's word, its error ratio (geometric mean over the textiles) and its test."""
    ratio = "—" if verdict.effect is None else f"{verdict.effect:.2f}×"
    return f"{test_word(verdict)}, {ratio} {verdict.evidence()}"


def markdown(records: dict, outcome: dict, shown: dict, shapes: dict) -> str:
    lines = ["# Table I across n_EC on textiles that stiffen — `python -m studies.sim_stiffening_table1`", "",
             f"Runs: {findings.runs_line({d: records[d]['provenance'] for d in ('stiffening', 'linear')})}. Rollout "
             "force MSE [N²] per test textile (mean over the seeds that tested it), the tests on the distinct test "
             "textiles (stats/verdicts.py).", "",
             "| textiles | e₅/e₁ median (range) | rising e₁<…<e₅ | task past the crimp | "
             + " | ".join(f"{v} mean MSE" for v in VARIANTS) + " |",
             "|---|---|---:|---:|" + "---:|" * len(VARIANTS)]
    for dataset in ("stiffening", "linear"):
        runs, shape = records[dataset]["runs"], shapes[dataset]
        means = " | ".join(f"{np.mean(list(errors(runs, v).values())):.3f}" for v in VARIANTS)
        lines.append(f"| {dataset} | {shape['median_last_over_first']:.2f} ({shape['min_last_over_first']:.2f}–"
                     f"{shape['max_last_over_first']:.2f}) | {shape['rising']} of {shape['textiles']} | "
                     + (f"{shape['task_past_the_crimp']} of {shape['textiles']}" if dataset == "stiffening" else "—")
                     + f" | {means} |")
    knits = shapes["knits"]
    lines += ["", f"The real knits' EC, for the shape (each knit's context trial): e₅/e₁ median "
              f"{knits['median_last_over_first']:.2f} ({knits['min_last_over_first']:.2f}–{knits['max_last_over_first']:.2f}), "
              f"rising on {knits['rising']} of {knits['textiles']}.", "",
              "A longer context against ec1 on each dataset, and the difference of effects, paired by k: ec_n/ec1 on "
              "the crimped cloth over ec_n/ec1 on the linear cloth of the same k (below 1: the longer context helps "
              "more where the textiles stiffen; no margin, so no equivalence). The front page's rows:", "",
              *findings.table_lines(shown, SHOWN), "",
              "ec1 against the baseline and the oracle, as Table I's rule:", "",
              "| comparison | stiffening textiles | linear textiles |", "|---|---|---|"]
    for key in ("ec1_vs_baseline", "ec1_vs_oracle"):
        cells = [outcome[d][key] for d in ("stiffening", "linear")]
        lines.append(f"| {key.replace('_vs_', ' vs ')} | " + " | ".join(cell(v) for v in cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main_guard("sim_stiffening_table1", main))
