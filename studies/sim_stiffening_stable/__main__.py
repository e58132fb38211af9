"""Can every crimped textile fitted to a real knit finish its dressing task? Step 1 of the non-linear
simulated dataset: studies/sim_stiffening's 16 fits, each whole episode under the stability guard
with a longer approach cap and substeps for stiff k, beside today's flat cloth (README.md: the
question, the rule and the verdict).

    python -m studies.sim_stiffening_stable [--jobs 2] [--out FILE.jsonl]

Rows go to the JSONL as they finish, so a rerun resumes; the write-up (FILE.md) and the figure
(FILE_strain.png) are made from all the rows at the end.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from elastic_context.io import write_text_atomic
from elastic_context.plots.figure import plt, save_figure
from studies.sim_stiffening.work import STRAIN_ALLOWANCE
from studies.sim_stiffening_stable import work
from studies.tasks import main_guard, run_tasks

HERE = Path(__file__).resolve().parent
MAX_APPROACH_M = 0.40  # the rule's cap (README.md: why this value)
COST_BAR = 2.0  # × the flat cloth's mean episode wall, measured in the same run
REFERENCE_K = (20.0, 70.0, 115.0)


def verdict(fits: list[dict], references: list[dict]) -> dict:
    """The rule's two conditions, the word they give, and the task's reach (reported beside it)."""
    stable = [r for r in fits if r["stable"]]
    today = float(np.mean([r["wall_s"] for r in references]))
    cost = float(np.mean([r["wall_s"] for r in stable])) / today if stable else None
    go = len(stable) == len(fits) and all(r["stable"] for r in references) and cost is not None and cost <= COST_BAR
    reached = [r["name"] for r in stable if r["task_strain"] > r["crimp"]]
    return {"stable": len(stable), "textiles": len(fits), "today_wall_s": today, "cost_ratio": cost,
            "word": "go" if go else "no-go", "reached": reached}


def markdown(fits: list[dict], references: list[dict], outcome: dict, figure: str) -> str:
    cost = f"{outcome['cost_ratio']:.2f}×" if outcome["cost_ratio"] is not None else "— (none stable)"
    lines = [
        "# Can every fitted crimped textile finish its dressing task? — `python -m studies.sim_stiffening_stable`", "",
        f"**Verdict: {outcome['word']}.** {outcome['stable']} of {outcome['textiles']} fitted textiles finish the whole "
        f"episode under the stability guard (the rule needs all); their mean episode costs {cost} the flat cloth's "
        f"(the rule allows {COST_BAR:g}×; the flat cloth's: {outcome['today_wall_s']:.1f} s, the mean at k = "
        f"{', '.join(r['name'] for r in references)}, in the same run). The settings: `simulate.max_approach_m` "
        f"{MAX_APPROACH_M:g} m, `simulate.task_stable_k` 119 (a stiffer textile's task step in ceil(k / 119) substeps).", "",
        f"**The task's reach.** The dressing task strains the cloth past its crimp (where it stiffens) on "
        f"{len(outcome['reached'])} of {outcome['stable']} stable fitted textiles"
        + ("." if len(outcome["reached"]) == outcome["stable"] else
           f"; on the other {outcome['stable'] - len(outcome['reached'])} its episode stays below the crimp, linear "
           "however well its stretch fits.")
        + " The strain is the longest column's, through the midpoints of its rows (sim/mesh.py `stretch_strain`), "
          "at contact and after each action.", "",
        "| textile | k | crimp | damping | substeps | episode | wall [s] | approach [m] | task's largest strain | past the crimp | F(a_max) [N] |",
        "|---|---:|---:|---:|---:|---|---:|---:|---:|---|---:|"]
    for row in fits + references:
        if row["stable"]:
            cells = (f"stable | {row['wall_s']:.1f} | {row['approach_m']:.3f} | {row['task_strain']:.3f} | "
                     f"{'yes' if row['task_strain'] > row['crimp'] else 'no'} | {row['force_at_a_max_n']:.2f}")
        else:
            cells = f"unstable: {row['reason']} | {row['wall_s']:.1f} | — | — | — | —"
        damping = "1.5 (the scene's)" if row["damping"] is None else f"{row['damping']:.3g}"
        label = row["name"] if row["kind"] == "fit" else f"flat cloth k = {row['name']}"
        lines.append(f"| {label} | {row['k']:.1f} | {row['crimp']:.2f} | {damping} | {row['substeps']} | {cells} |")
    lines += ["", f"![the task's largest strain against the crimp]({figure})", ""]
    return "\n".join(lines)


def plot(path: Path, fits: list[dict]) -> None:
    fig, axis = plt.subplots(figsize=(4.6, 3.8))
    for row in fits:
        if row["stable"]:
            axis.plot(row["crimp"], row["task_strain"], "o", color="C0" if row["task_strain"] > row["crimp"] else "C3")
    top = 1.1 * max([r["crimp"] for r in fits] + [r.get("task_strain", 0.0) for r in fits])
    axis.plot([0, top], [0, top], "k:", label="strain = crimp (the cloth starts to stiffen)")
    axis.set(xlabel="the fitted crimp", ylabel="the dressing task's largest strain", xlim=(0, top), ylim=(0, top),
             title="Does the task reach the stiffening?")
    axis.legend(fontsize=7)
    save_figure(fig, path, dpi=100)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--params", help="whose simulate settings (default: params.yaml)")
    parser.add_argument("--out", type=Path, default=HERE / "sim_stiffening_stable.jsonl")
    args = parser.parse_args()
    fitted = work.fitted_textiles()
    tasks = [{"kind": "reference", "name": f"{k:g}", "k": k, "crimp": 0.0, "damping": None,
              "max_stretch_strain": 0.0} for k in REFERENCE_K]
    tasks += [{"kind": "fit", "name": f["name"], "k": f["k"], "crimp": f["crimp"], "damping": f["damping"],
               "max_stretch_strain": STRAIN_ALLOWANCE * f["strain_range"] + 0.3} for f in fitted]
    rows = run_tasks([{**task, "params": args.params, "max_approach_m": MAX_APPROACH_M} for task in tasks],
                     work.run, args.out, args.jobs, work.key, unit="episodes")
    references = [r for r in rows if r["kind"] == "reference"]
    fits = [r for r in rows if r["kind"] == "fit"]
    outcome = verdict(fits, references)
    figure = args.out.with_name(args.out.stem + "_strain.png")
    plot(figure, fits)
    write_text_atomic(args.out.with_suffix(".md"), markdown(fits, references, outcome, figure.name))
    print(json.dumps({key: outcome[key] for key in ("word", "stable", "cost_ratio")} | {"reached": len(outcome["reached"])}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("sim_stiffening_stable", main))
