"""Two calibrations of the simulated pulling margins, side by side on the same test plans.

    python -m studies.sim_calibration_schemes --inner-cv BEFORE/reports/pull_detail.json \
        --cross AFTER/reports/pull_detail.json [--markdown studies/sim_calibration_schemes/sim_calibration_schemes.md]

`--inner-cv`: the pull stage's detail from a pipeline that calibrated on an inner cross-validation
(stage calibrate_sim: 4 more models per run, the validation and held-out training textiles pooled
over the seeds, one margin per limit). `--cross`: the detail of today's cross-conformal
calibration (each seed on the runs' out-of-fold forecasts, less its own test textiles; one margin
per seed and limit). Both must judge the same plans: the same (seed, textile, limit) pulls with the
same furthest safe stop, which the script checks (the same models and episodes: byte-identical
train_sim outputs). Per variant and plan: the margin per limit (the cross scheme's median over the
seeds), violations, violation rate and median efficiency over every (limit, pull) plan, and the
efficiency of the two paired over the same plans (Wilcoxon signed-rank, two-sided, zero
differences dropped).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy import stats


def plans(detail: dict) -> dict:
    """{variant: {plan: [row, …]}} over every limit, and the margins {variant: {plan: [δ per limit]}}."""
    rows, margins = {}, {}
    for variant, by_limit in detail["sim"].items():
        for limit, by_plan in by_limit.items():
            for plan, entry in by_plan.items():
                rows.setdefault(variant, {}).setdefault(plan, []).extend(
                    {**row, "limit": limit} for row in entry["rows"])
                margins.setdefault(variant, {}).setdefault(plan, []).append(entry["margin_n"])
    return rows, margins


def key(row: dict) -> tuple:
    return row["limit"], row["seed"], row["textile"]


def compare(inner: dict, cross: dict) -> list[dict]:
    inner_rows, inner_margins = plans(inner)
    cross_rows, cross_margins = plans(cross)
    out = []
    for variant in cross_rows:
        for plan in ("uncalibrated", "alpha0.05", "alpha0.1"):
            a, b = inner_rows[variant].get(plan), cross_rows[variant].get(plan)
            if a is None or b is None:
                continue
            truth_a, truth_b = {key(r): r["best"] for r in a}, {key(r): r["best"] for r in b}
            if truth_a != truth_b:
                raise SystemExit(f"{variant} {plan}: the two details judge different plans (other models or episodes)")
            by_key = {key(r): r["efficiency"] for r in a}
            differences = np.array([r["efficiency"] - by_key[key(r)] for r in b])
            p = (float(stats.wilcoxon(differences, alternative="two-sided").pvalue) if np.any(differences != 0)
                 else None)
            out.append({"variant": variant, "plan": plan, "plans": len(b),
                        "inner": summary(a, inner_margins[variant][plan]),
                        "cross": summary(b, cross_margins[variant][plan]),
                        "cross_more_efficient": int(np.sum(differences > 0)),
                        "cross_less_efficient": int(np.sum(differences < 0)), "p_wilcoxon": p})
    return out


def summary(rows: list[dict], margins: list) -> dict:
    violations = sum(r["violation"] for r in rows)
    return {"margins_n": margins, "violations": violations, "violation_rate": violations / len(rows),
            "median_efficiency": float(np.median([r["efficiency"] for r in rows]))}


def fmt(margins) -> str:
    return " / ".join("∞" if m is None else f"{m:.3f}" for m in margins)


def markdown(rows: list[dict]) -> str:
    lines = ["| variant | plan | δ per limit, inner CV [N] | δ per limit, cross (median over seeds) [N] | violations "
             "inner / cross | median efficiency inner / cross | cross more / less efficient | p |",
             "|---|---|---|---|---|---|---|---:|"]
    for r in rows:
        p = "—" if r["p_wilcoxon"] is None else f"{r['p_wilcoxon']:.3g}"
        lines.append(f"| {r['variant']} | {r['plan']} | {fmt(r['inner']['margins_n'])} | {fmt(r['cross']['margins_n'])} | "
                     f"{r['inner']['violations']} / {r['cross']['violations']} of {r['plans']} | "
                     f"{100 * r['inner']['median_efficiency']:.0f} % / {100 * r['cross']['median_efficiency']:.0f} % | "
                     f"{r['cross_more_efficient']} / {r['cross_less_efficient']} | {p} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inner-cv", type=Path, required=True)
    parser.add_argument("--cross", type=Path, required=True)
    parser.add_argument("--markdown", type=Path, default=None)
    args = parser.parse_args()
    rows = compare(json.loads(args.inner_cv.read_text()), json.loads(args.cross.read_text()))
    text = markdown(rows)
    print(text)
    if args.markdown is not None:
        args.markdown.write_text(text)


if __name__ == "__main__":
    main()
