"""Real textiles beyond the training range: how ec_curve's extension past it was chosen, and the
reported seeds of the chosen setting.

    python -m studies.real_extrapolation select [--seeds 6 7 8 9 10 11] [--cut 1.0] [--jobs 2]
        [--split stitch] [--protocols cut full]
    python -m studies.real_extrapolation report [--seeds 0 1 2 3 4 5] [--jobs 2]
    python -m studies.real_extrapolation worst-case

Both train through the stage's own code (`training.real.train_and_evaluate`, params.yaml's
train_real settings unless a flag says otherwise), one thread per run, `--jobs` runs at a time.
Finished runs are kept in the output's JSONL and skipped on a rerun, so either command resumes.

`select` compares, on stitch splits that the reported tables do not use (seeds 6–11), every
combination of
- ec_curve's base past the last EC point (`train_real.ec_curve_tail`): `tangent` or `curvature`;
- its correction past the training range (`train_real.ec_curve_beyond`): `free`, `hold`, `fade`,
  `base` (none: the forecast is the base curve there), `plateau` (none, but never below the
  forecast at the edge)
under two protocols: `full`, the stage's training data, and `cut`, the same training curves cut at
u = `--cut` (1.0: the last EC point, so every test frame past it is beyond the range). The
correction past the range does not change training, so one trained model is scored with each
`beyond`. The paper MLP is scored under both protocols too. It writes
studies/real_extrapolation/real_extrapolation_selection.{jsonl,md}. With `--split stretch --seeds 0 1 2 3 4 5 --protocols
full` it scores every candidate on the stretch split (studies/real_extrapolation/real_extrapolation_stretch_seeds0-5.md).
`--split inner_stretch` runs the stretch protocol on the 12 textiles the reported stretch split
trains on (their 4 stretchiest held out).

`worst-case` reads those runs (selection cut and full, inner stretch, stretch) and chooses the
extension past the training range by its worst case over all of them: the candidate whose largest
ratio to the cubic, over every protocol and n_EC, is the smallest
(studies/real_extrapolation/real_extrapolation_worst_case.md).

`report` trains every split × model × n_EC × seed of the params (seeds 0–5 by default: the paper
profile's), keeps each run's results in studies/real_extrapolation/real_nec_seeds0-5/runs.jsonl, and writes the report
module's tables and figures from them there (reports/real.py, as the report stage does).

Pooled MSE: the squared force errors of all of a run's test frames on either side of its training
range, averaged (real_samples.range_scores); across seeds, mean ± std (ddof = 1).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent  # this study's folder: its records
ROOT = HERE.parents[1]

from elastic_context.config import load_params
from elastic_context.io import write_text_atomic
from studies.real_extrapolation import work
from studies.tasks import main_guard, read_rows, run_tasks

TAILS = ("tangent", "curvature")
def _run_all(tasks: list[dict], worker, out: Path, jobs: int, dataset: str, params: str) -> list[dict]:
    """Runs the tasks not yet in `out` (JSONL, one line per finished task), `jobs` at a time; every row of `out`."""
    run_tasks(tasks, worker, out, jobs, work.key, work.init, (dataset, params), preload=work.PRELOAD)
    return read_rows(out)


def _mean_std(values) -> str:
    values = np.asarray([v for v in values if v is not None], dtype=float)
    if values.size == 0:
        return "—"
    return f"{values.mean():.2f} ± {values.std(ddof=1):.2f}" if values.size > 1 else f"{values.mean():.2f}"


def selection_markdown(rows: list[dict], seeds: list[int], cut: float, split: str) -> str:
    purposes = {"stitch": "stitch splits the reported tables do not use.",
                "inner_stretch": "the stretch protocol on the 12 textiles the reported stretch split trains on (its 4 "
                                 "stretchiest held out, the reported 4 never used)."}
    purpose = purposes.get(split, f"the {split} split, seeds the reported tables use.") + (
        " One of the protocols over which `worst-case` chooses the extension by its worst case "
        "(studies/real_extrapolation/real_extrapolation_worst_case.md).")
    title = "choosing ec_curve's extension" if split == "stitch" else f"every candidate on the {split} split"
    lines = [f"# Real textiles beyond the training range: {title}", "",
             f"`python -m studies.real_extrapolation select --split {split} --seeds {' '.join(map(str, seeds))} "
             f"--cut {cut:g}`: {purpose} Pooled force MSE [N²] of the test frames beyond the "
             "training range (u > the largest training u) and within it, mean ± std over seeds (ddof = 1); "
             "*ratio*: the mean over seeds of the model's beyond MSE over the monotone cubic's (the no-learning "
             "reference, end tangent) on the same frames; *wins*: seeds on which the model's beyond MSE is the "
             "lower; *softening*: forecasts (one per test trial) whose force falls anywhere as the strain grows. Protocol `cut`: training curves cut at u = "
             f"{cut:g}; `full`: the stage's training data (beyond frames only where a split holds out a stretchier "
             "textile than any it trains on).", ""]
    for protocol in sorted({r["protocol"] for r in rows}):
        subset = [r for r in rows if r["protocol"] == protocol]
        lines += [f"## Protocol `{protocol}`", "",
                  "| model | tail | beyond | n_EC | beyond frames | model, beyond | cubic, beyond | ratio | wins | "
                  "model, within | cubic, within | softening |", "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        combos = sorted({(r["model"], r["tail"], r["beyond"]) for r in subset}, key=lambda c: (c[0] != "ec_curve", c))
        for model, tail, beyond in combos:
            for n_ec in sorted({r["n_ec"] for r in subset}):
                runs = sorted((r for r in subset if (r["model"], r["tail"], r["beyond"], r["n_ec"]) == (model, tail, beyond, n_ec)),
                              key=lambda r: r["seed"])
                with_beyond = [r for r in runs if r["model_scores"]["beyond_mse"] is not None]
                m = [r["model_scores"]["beyond_mse"] for r in with_beyond]
                c = [r["pchip_scores"]["beyond_mse"] for r in with_beyond]
                ratio = f"{np.mean(m) / np.mean(c):.2f}" if with_beyond else "—"
                wins = f"{sum(a < b for a, b in zip(m, c))}/{len(with_beyond)}"
                frames = sum(r["model_scores"]["beyond_frames"] for r in runs)
                lines.append(f"| {model} | {tail if model == 'ec_curve' else '—'} | {beyond if model == 'ec_curve' else '—'} "
                             f"| {n_ec} | {frames} | {_mean_std(m)} | {_mean_std(c)} | {ratio} | {wins} | "
                             f"{_mean_std(r['model_scores']['within_mse'] for r in runs)} | "
                             f"{_mean_std(r['pchip_scores']['within_mse'] for r in runs)} | "
                             f"{sum(r['softening_forecasts'] for r in runs)}/{sum(r['forecasts'] for r in runs)} |")
        lines.append("")
    return "\n".join(lines)


def select(args) -> None:
    tasks = [{"protocol": protocol, "cut": args.cut if protocol == "cut" else None, "split": args.split, "model": model,
              "tail": tail, "n_ec": n_ec, "seed": seed}
             for protocol in args.protocols for model in ("ec_curve", "mlp") for tail in (TAILS if model == "ec_curve" else ("tangent",))
             for n_ec in args.n_ec for seed in args.seeds]
    name = "selection" if args.split == "stitch" else f"{args.split}_seeds{args.seeds[0]}-{args.seeds[-1]}"
    out = args.records / f"real_extrapolation_{name}.jsonl"
    rows = _run_all(tasks, work.select_run, out, args.jobs, args.dataset, args.params)
    text = selection_markdown(rows, args.seeds, args.cut, args.split)
    write_text_atomic(out.with_suffix(".md"), text)
    print(text)


PROTOCOLS = (("selection.jsonl", "cut", "cut", "the stitch selection splits (seeds 6–11), training cut at u = 1"),
             ("selection.jsonl", "full", "stitch", "the same splits, the stage's training data"),
             ("inner_stretch_seeds0-1.jsonl", "full", "inner stretch",
              "the stretch protocol on the stretch split's 12 training textiles (seeds 0–1)"),
             ("stretch_seeds0-5.jsonl", "full", "stretch", "the stretch split (seeds 0–5)"))


def beyond_ratios(rows: list[dict]) -> dict[tuple, dict[int, float]]:
    """Per ec_curve candidate (tail, beyond) and n_EC: mean over seeds of its beyond-range MSE over the
    mean of the monotone cubic's on the same frames (the seeds with frames beyond the range)."""
    cells: dict[tuple, dict[int, float]] = {}
    for row in rows:
        if row["model"] != "ec_curve" or row["model_scores"]["beyond_mse"] is None:
            continue
        cells.setdefault((row["tail"], row["beyond"]), {}).setdefault(row["n_ec"], []).append(
            (row["model_scores"]["beyond_mse"], row["pchip_scores"]["beyond_mse"]))
    return {c: {n: float(np.mean([m for m, _ in v]) / np.mean([r for _, r in v])) for n, v in by_n.items()}
            for c, by_n in cells.items()}


def worst_case(args) -> None:
    """Every ec_curve candidate's beyond-range ratio to the cubic over every protocol (the JSONLs of
    `select`), and the one chosen by the rule fixed before they were read: the smallest worst
    case over all protocols and n_EC; ties by the smaller mean over the same cells."""
    tables, softening = {}, {}
    for name, protocol, label, _ in PROTOCOLS:
        path = args.records / f"real_extrapolation_{name}"
        rows = [r for r in map(json.loads, path.read_text().splitlines()) if r["protocol"] == protocol]
        tables[label] = beyond_ratios(rows)
        for row in rows:
            if row["model"] == "ec_curve":
                counts = softening.setdefault((row["tail"], row["beyond"]), [0, 0])
                counts[0] += row["softening_forecasts"]
                counts[1] += row["forecasts"]
    candidates = sorted(set.intersection(*(set(t) for t in tables.values())))
    n_ecs = sorted({n for t in tables.values() for by_n in t.values() for n in by_n})
    columns = [(label, n) for label in tables for n in n_ecs if any(n in tables[label].get(c, {}) for c in candidates)]
    scored = []
    for candidate in candidates:
        values = [tables[label][candidate][n] for label, n in columns if n in tables[label][candidate]]
        scored.append((round(max(values), 2), float(np.mean(values)), candidate))  # float32 forecasts: ties at 2 decimals
    scored.sort()
    (worst, mean, chosen), (next_worst, next_mean, runner_up) = scored[0], scored[1]
    lines = ["# ec_curve beyond its training range: the extension chosen for its worst case", "",
             "`python -m studies.real_extrapolation worst-case`, from the runs of `select` under every protocol "
             "there is (studies/real_extrapolation/real_extrapolation_*.jsonl). Each cell: the mean over seeds of ec_curve's force MSE on the "
             "test frames beyond its training range (u > the largest training u) over the monotone cubic's (end "
             "tangent) on the same frames. The rule, fixed before these were read: choose the candidate whose "
             "largest cell over every protocol and n_EC is the smallest; ties (at the table's two decimals) by the "
             "smaller mean over the same cells. The mean alone is not the criterion. *Softening forecasts*: test "
             "forecasts (one per test trial, every protocol and n_EC) whose force falls anywhere as the strain grows: "
             "for `base` mostly at the range's edge, where a positive correction is dropped.", "",
             "| tail | beyond | " + " | ".join(f"{label}, n_EC {n}" for label, n in columns)
             + " | worst | mean | softening forecasts |",
             "|---|---|" + "---:|" * (len(columns) + 3)]
    for candidate_worst, candidate_mean, (tail, beyond) in scored:
        cells = [tables[label][(tail, beyond)].get(n) for label, n in columns]
        mark = "**" if (tail, beyond) == chosen else ""
        lines.append(f"| {mark}{tail}{mark} | {mark}{beyond}{mark} | "
                     + " | ".join("—" if c is None else f"{c:.2f}" for c in cells)
                     + f" | {candidate_worst:.2f} | {candidate_mean:.2f} | "
                     f"{softening[(tail, beyond)][0]}/{softening[(tail, beyond)][1]} |")
    tie = (f"tied at the worst case with tail `{runner_up[0]}`, beyond `{runner_up[1]}`; the tie goes to the smaller "
           f"mean, {mean:.2f} against {next_mean:.2f}" if next_worst == worst
           else f"the next best worst case is {next_worst:.2f}×, tail `{runner_up[0]}`, beyond `{runner_up[1]}`")
    lines += ["", "Protocols: " + "; ".join(f"*{label}*: {text}" for _, _, label, text in PROTOCOLS) + ".", "",
              f"Chosen: tail `{chosen[0]}`, beyond `{chosen[1]}`: its worst case is {worst:.2f}× the cubic ({tie})."]
    text = "\n".join(lines) + "\n"
    write_text_atomic(args.records / "real_extrapolation_worst_case.md", text)
    print(text)


def report(args) -> None:
    from elastic_context.io import write_json_atomic
    from elastic_context.reports import real as real_report

    cfg = load_params(args.params).train_real
    out_dir = args.records / f"real_nec_seeds{args.seeds[0]}-{args.seeds[-1]}"
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = [{"split": split, "model": model, "n_ec": n_ec, "seed": seed}
             for split in cfg.splits for model in cfg.models for n_ec in cfg.n_ec for seed in args.seeds]
    rows = _run_all(tasks, work.report_run, out_dir / "runs.jsonl", args.jobs, args.dataset, args.params)
    with tempfile.TemporaryDirectory() as scratch:  # the stage's results layout, which the report reads
        results = Path(scratch)
        for row in rows:
            write_json_atomic(results / row["split"] / row["model"] / str(row["n_ec"]) / f"{row['seed']}.json",
                              row["detail"])
        real_report.write_report(results, out_dir, cfg.splits, cfg.models, cfg.n_ec, args.seeds)
    print((out_dir / "real_nec.md").read_text())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    for name, default_seeds in (("select", list(range(6, 12))), ("report", list(range(0, 6)))):
        sub = commands.add_parser(name)
        sub.add_argument("--dataset", default="data/real/dataset.h5")
        sub.add_argument("--params", default="params.yaml")
        sub.add_argument("--seeds", type=int, nargs="+", default=default_seeds)
        sub.add_argument("--jobs", type=int, default=2)
        sub.add_argument("--records", type=Path, default=HERE, help="where its JSONL and tables go (default: this folder)")
    commands.choices["select"].add_argument("--n-ec", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    commands.choices["select"].add_argument("--cut", type=float, default=1.0)
    commands.choices["select"].add_argument("--split", choices=("stitch", "stretch", "inner_stretch"), default="stitch")
    commands.choices["select"].add_argument("--protocols", nargs="+", choices=("cut", "full"), default=["cut", "full"])
    commands.add_parser("worst-case", help="choose ec_curve's extension by its worst case over every protocol").add_argument(
        "--records", type=Path, default=HERE, help="where the JSONLs of select are and its table goes (default: this folder)")
    args = parser.parse_args()
    {"select": select, "report": report, "worst-case": worst_case}[args.command](args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("real_extrapolation", main))
