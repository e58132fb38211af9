"""Can PyBullet's cloth follow a real knit's loading curve? A crimped (zigzag) mass–spring cloth is
fitted to each real textile's curve, and the fitted textile's whole episode is simulated under the
stability guard beside today's flat cloth (README.md: the question, the rule and the verdict).

    python -m studies.sim_stiffening [--jobs 2] [--evaluations 14] [--textiles ID ...] [--out FILE.jsonl]

Rows go to the JSONL as they finish, so a rerun resumes; the write-up (FILE.md) and the figure
(FILE_curves.png) are made from all the rows at the end.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from elastic_context.data.real_dataset import read_dataset
from elastic_context.io import write_text_atomic
from elastic_context.plots.figure import plt, save_figure
from studies.sim_stiffening import work
from studies.tasks import main_guard, run_tasks

HERE = Path(__file__).resolve().parent
PASSING_RMS = 0.15  # the rule, fixed before any fit was scored
NEEDED_SHARE = 12 / 16  # of the real textiles: the 12 of 16
COST_BAR = 2.0  # × today's cost per textile


def flat_best(flat: dict[str, dict], name: str) -> dict | None:
    """The flat cloth's best stretch for the textile `name`, where it has one."""
    return (flat.get(name) or {}).get("best")


def verdict(fits: list[dict], references: list[dict], total: int) -> dict:
    """The rule's three conditions and the word they give."""
    close = [r["name"] for r in fits if r["best"] and r["best"]["rms_of_peak"] <= PASSING_RMS]
    stable = [r["name"] for r in fits if r["episode"] and r["episode"]["stable"]]
    today = float(np.mean([r["wall_s"] for r in references]))
    walls = [r["episode"]["wall_s"] for r in fits if r["episode"] and r["episode"]["stable"]]
    cost = float(np.mean(walls)) / today if walls else None
    needed = math.ceil(NEEDED_SHARE * total)
    go = len(close) >= needed and len(stable) == total and cost is not None and cost <= COST_BAR
    return {"close": close, "stable": stable, "textiles": total, "needed": needed, "today_wall_s": today,
            "cost_ratio": cost, "word": "go" if go else "no-go"}


def markdown(fits: list[dict], flat: dict[str, dict], references: list[dict], outcome: dict, figure: str) -> str:
    lines = [
        "# Can PyBullet's cloth follow a real knit's loading curve? — `python -m studies.sim_stiffening`", "",
        f"**Verdict: {outcome['word']}.** {len(outcome['close'])} of {outcome['textiles']} real curves are followed "
        f"within {100 * PASSING_RMS:.0f} % RMS of their peak (the rule needs {outcome['needed']}); "
        f"{len(outcome['stable'])} of {outcome['textiles']} fitted textiles are stable through the dressing task "
        "(the rule needs all); their mean episode costs "
        + (f"{outcome['cost_ratio']:.2f}×" if outcome["cost_ratio"] is not None else "— (none stable)")
        + f" today's (the rule allows {COST_BAR:g}×; today's: {outcome['today_wall_s']:.1f} s, the mean of the flat "
          f"cloth at k = {', '.join(r['name'] for r in references)}, measured in the same run).", "",
        "| real textile | strain range | peak [kPa, sim units] | start k, crimp, damping | best k, crimp, damping | stretches | RMS / peak | "
        "episode | episode wall [s] | flat cloth: best k, damping | its RMS / peak |",
        "|---|---:|---:|---|---|---:|---:|---|---:|---|---:|"]
    for row in fits:
        best, ep = row["best"], row["episode"]
        fitted = f"{best['k']:.1f}, {best['crimp']:.2f}, {best['damping']:.3g}" if best else "—"
        rms = f"{100 * best['rms_of_peak']:.1f} %" if best else "—"
        state = "—" if ep is None else ("stable" if ep["stable"] else f"unstable: {ep['reason']}")
        wall = "—" if ep is None else f"{ep['wall_s']:.1f}"
        plain = flat_best(flat, row["name"])
        plain_cells = (f"{plain['k']:.1f}, {plain['damping']:.3g} | {100 * plain['rms_of_peak']:.1f} %" if plain
                       else "— | —")
        lines.append(f"| {row['name']} | {row['strain_range']:.2f} | {row['peak_pa'] / 1000:.1f} | "
                     f"{row['start']['k']:.1f}, {row['start']['crimp']:.2f}, {row['start']['damping']:g} | {fitted} | "
                     f"{len(row['attempts'])} | {rms} | {state} | {wall} | {plain_cells} |")
    lines += ["", "How far each attempt got:", ""]
    for label, rows in (("the crimped cloth, fitted over k, crimp and damping", fits),
                        ("today's flat cloth, fitted over k and damping alone", list(flat.values()))):
        scores = sorted(100 * r["best"]["rms_of_peak"] for r in rows if r["best"])
        within = sum(score <= 100 * PASSING_RMS for score in scores)
        if scores:
            lines.append(f"- {label[0].upper()}{label[1:]}: {within} of {len(rows)} curves within "
                         f"{100 * PASSING_RMS:.0f} %; RMS / peak median {np.median(scores):.1f} %, worst {scores[-1]:.1f} %.")
    paired = [(r["best"]["rms_of_peak"], flat_best(flat, r["name"])["rms_of_peak"]) for r in fits
              if r["best"] and flat_best(flat, r["name"])]
    if paired:
        lines.append(f"- The crimp lowers the RMS on {sum(a < b for a, b in paired)} of {len(paired)} textiles.")
    unstable = [f"{r['name']} ({r['episode']['reason']})" for r in fits if r["episode"] and not r["episode"]["stable"]]
    if unstable:
        lines.append(f"- The episodes the guard stopped: {'; '.join(unstable)}.")
    failed = [(row["name"], a["failed"]) for row in fits for a in row["attempts"] if "failed" in a]
    lines += ["", f"Fitting stretches the guard stopped: {len(failed)} of {sum(len(r['attempts']) for r in fits)}"
              + (" (" + "; ".join(f"{name}: {reason}" for name, reason in failed[:6]) + (" …" if len(failed) > 6 else "")
                 + ")" if failed else "") + ".", "", f"![real and simulated curves]({figure})", ""]
    return "\n".join(lines)


def plot(path: Path, fits: list[dict], flat: dict[str, dict], real: dict[str, tuple]) -> None:
    columns = 4
    rows = -(-len(fits) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 2.6 * rows), squeeze=False)
    for axis, row in zip(axes.ravel(), fits):
        strain, stress = real[row["name"]]
        axis.plot(strain, np.asarray(stress) / 1000, "k-", label="real (mapped)")
        if row["best"]:
            sim_strain, sim_stress = row["best"]["curve"]
            axis.plot(sim_strain, np.asarray(sim_stress) / 1000, "C1--",
                      label=f"crimped cloth, {100 * row['best']['rms_of_peak']:.0f} % RMS")
        plain = flat_best(flat, row["name"])
        if plain:
            axis.plot(*(np.asarray(c) / d for c, d in zip(plain["curve"], (1, 1000))), "C0:",
                      label=f"flat cloth, {100 * plain['rms_of_peak']:.0f} % RMS")
        axis.set(title=row["name"], xlim=(0, 1.05 * strain[-1]), xlabel="strain", ylabel="stress [kPa]")
        axis.title.set_fontsize(8)
        axis.legend(fontsize=6)
    for axis in axes.ravel()[len(fits):]:
        axis.axis("off")
    save_figure(fig, path, dpi=90)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--evaluations", type=int, default=24, help="fitting stretches per textile at most")
    parser.add_argument("--textiles", nargs="+", help="real textile ids (default: all of the dataset)")
    parser.add_argument("--reference-k", type=float, nargs="+", default=[20.0, 70.0, 115.0])
    parser.add_argument("--dataset", default="data/real/dataset.h5")
    parser.add_argument("--params", help="whose simulate and real settings (default: params.yaml)")
    parser.add_argument("--out", type=Path, default=HERE / "sim_stiffening.jsonl")
    args = parser.parse_args()
    names = args.textiles or [t.sample_id for t in read_dataset(args.dataset)[0]]
    references = run_tasks([{"kind": "reference", "name": f"{k:g}", "params": args.params} for k in args.reference_k],
                           work.run, args.out, args.jobs, work.key, unit="flat textiles")
    modulus = float(np.mean([r["secant_modulus_per_k"] for r in references]))
    scale = work.scale_of(args.params)
    rows = run_tasks([{"kind": kind, "name": name, "params": args.params, "dataset": args.dataset,
                       "scale": scale, "flat_modulus_per_k": modulus,
                       "evaluations": args.evaluations if kind == "fit" else args.evaluations // 2}
                      for name in names for kind in ("fit", "fit_flat")],
                     work.run, args.out, args.jobs, work.key, unit="fits")
    fits = [row for row in rows if row["kind"] == "fit"]
    flat = {row["name"]: row for row in rows if row["kind"] == "fit_flat"}
    outcome = verdict(fits, references, len(names))
    figure = args.out.with_name(args.out.stem + "_curves.png")
    plot(figure, fits, flat, {name: work.real_curve(args.dataset, name, scale) for name in names})
    write_text_atomic(args.out.with_suffix(".md"), markdown(fits, flat, references, outcome, figure.name))
    print(json.dumps({key: outcome[key] for key in ("word", "cost_ratio")} | {"close": len(outcome["close"]),
                                                                              "stable": len(outcome["stable"])}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("sim_stiffening", main))
