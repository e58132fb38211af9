"""The simulated pulls' cross-conformal margins with one fold repetition and with two, on the same plans.

    python -m studies.sim_calibration_repetitions --one ONE/reports/pull_detail.json \
        --two TWO/reports/pull_detail.json [--markdown studies/sim_calibration_repetitions/sim_calibration_repetitions.md]

`--one`: the pull stage's detail of the default profile (train_sim seeds 0-4: one repetition of
5-fold cross-validation). `--two`: a pipeline with seeds 0-9 (a second repetition) and
`pull.alphas` holding α/2 = 0.025, e.g. a copy of the project run with
`make exp SET="train_sim.seeds=[0,1,2,3,4,5,6,7,8,9] pull.alphas=[0.025,0.05,0.1]"`.

Cross-conformal (CV+) bounds the violation rate by 2α, not α: the rule that guarantees a 5 %
bar without a score is α = 2.5 %, which needs 39 calibration pulls a seed. One repetition has
26-31 (its margin is then infinite); two have more than 50. The second repetition's models are
runs of their own, so this is no extra calibration training, but it doubles train_sim.

Per variant, on the plans both details judge (seeds 0-4: the same models, test textiles and
furthest safe stops, which the script checks): violations and median efficiency of the default
(one repetition, α = 5 %), of the guaranteed rule (two repetitions, α = 2.5 %) and of two
repetitions at α = 5 %, with the guaranteed rule's efficiency paired against the default's
(Wilcoxon signed-rank, two-sided, zero differences dropped); and over all of the second detail's
plans (seeds 0-9).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy import stats
from studies.sim_calibration_schemes.__main__ import key, plans, summary

SCHEMES = (("one repetition, α = 5 %", "one", "alpha0.05"), ("two repetitions, α = 2.5 %", "two", "alpha0.025"),
           ("two repetitions, α = 5 %", "two", "alpha0.05"))


def compare(one: dict, two: dict) -> list[dict]:
    rows = {"one": plans(one)[0], "two": plans(two)[0]}
    out = []
    for variant in rows["one"]:
        common = {key(r) for r in rows["one"][variant]["alpha0.05"]}
        truth = {name: {key(r): r["best"] for r in rows[name][variant]["alpha0.05"] if key(r) in common}
                 for name in rows}
        if truth["one"] != truth["two"]:
            raise SystemExit(f"{variant}: the two details judge the shared seeds' plans differently (other models)")
        shared = {label: sorted((r for r in rows[name][variant][plan] if key(r) in common), key=key)
                  for label, name, plan in SCHEMES}
        default, guaranteed = (np.array([r["efficiency"] for r in shared[label]]) for label, _, _ in SCHEMES[:2])
        differences = guaranteed - default
        p = float(stats.wilcoxon(differences, alternative="two-sided").pvalue) if np.any(differences != 0) else None
        everything = {label: rows[name][variant][plan] for label, name, plan in SCHEMES[1:]}
        out.append({"variant": variant, "shared_plans": len(common),
                    "shared": {label: summary(r, []) for label, r in shared.items()},
                    "all_plans": len(everything[SCHEMES[1][0]]),
                    "all": {label: summary(r, []) for label, r in everything.items()},
                    "guaranteed_more_efficient": int(np.sum(differences > 0)),
                    "guaranteed_less_efficient": int(np.sum(differences < 0)), "p_wilcoxon": p})
    return out


def cell(entry: dict, plans_count: int) -> str:
    return f"{entry['violations']} / {plans_count} at {entry['median_efficiency']:.0%}"


def markdown(rows: list[dict]) -> str:
    labels = [label for label, _, _ in SCHEMES]
    lines = ["On the shared plans (seeds 0-4): violations / plans at median efficiency.", "",
             "| variant | " + " | ".join(labels) + " | α = 2.5 % more / less efficient than the default | p |",
             "|---|" + "---:|" * (len(labels) + 2)]
    for r in rows:
        p = "–" if r["p_wilcoxon"] is None else f"{r['p_wilcoxon']:.3g}"
        lines.append(f"| {r['variant']} | " + " | ".join(cell(r["shared"][label], r["shared_plans"]) for label in labels)
                     + f" | {r['guaranteed_more_efficient']} / {r['guaranteed_less_efficient']} | {p} |")
    lines += ["", "Over every plan of the two-repetition pipeline (seeds 0-9):", "",
              "| variant | " + " | ".join(labels[1:]) + " |", "|---|" + "---:|" * (len(labels) - 1)]
    for r in rows:
        lines.append(f"| {r['variant']} | " + " | ".join(cell(r["all"][label], r["all_plans"]) for label in labels[1:])
                     + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--one", type=Path, required=True, help="pull_detail.json of the default profile (seeds 0-4)")
    parser.add_argument("--two", type=Path, required=True, help="pull_detail.json with seeds 0-9 and α = 0.025")
    parser.add_argument("--markdown", type=Path, help="also write the tables here")
    args = parser.parse_args()
    rows = compare(json.loads(args.one.read_text()), json.loads(args.two.read_text()))
    text = markdown(rows)
    print(json.dumps(rows, indent=1))
    print(text)
    if args.markdown:
        args.markdown.write_text("# Cross-conformal margins with one and two fold repetitions\n\n"
                                 f"`python -m studies.sim_calibration_repetitions --one {args.one} --two {args.two}`"
                                 ": ONE is the default profile's pipeline, TWO the same with train_sim.seeds 0-9 and "
                                 "pull.alphas [0.025, 0.05, 0.1] (the module docstring says what each column is).\n\n"
                                 + text)


if __name__ == "__main__":
    main()
