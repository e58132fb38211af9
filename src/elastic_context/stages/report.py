"""Stage report: the runs of the params → reports/ (Table I, real n_EC table, figures, index.html with
the pull stage's force-limited pulling and the sim_to_real stage's sections).

Reads exactly the runs that params.yaml lists (train_real.n_ec × seeds, train_sim.variants ×
seeds): a metrics file left over from an earlier params set is not mixed in, and a missing one
is an error naming it.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

# first: in a stage's own process it holds the cyclic collector until the imports below are done (stages/entry.py)
from elastic_context.stages.entry import add_path_options, stage_main

from elastic_context.tracking import machine
from elastic_context.tracking import mlflow_runs
from elastic_context.config import load_params
from elastic_context.errors import DataError, ElasticContextError
from elastic_context.io import atomic_path, remove_stale_temporaries
from elastic_context.reports import glance, html, real, sim

COPIED_FIGURES = (  # (source written by a data stage, name under reports/figures, caption)
    ("data/sim/stress_strain.png", "fig3_sim_stress_strain.png",
     "Paper Fig. 3: simulated context stretch (stress–strain with the EC points) and the dressing-task force."),
    ("data/real/curves.png", "fig6a_real_force_profiles.png",
     "Paper Fig. 6a: real loading curves of a near-linear (blue) and a non-linear (red) textile, with their EC points."),
)


# the studies whose verdicts the glance shows beyond the paper, each row with its runs' provenance
# (studies/findings.py; paths from the repository root, as dvc.yaml declares them)
FINDINGS = ("studies/sim_stiffening_table1/findings.json", "studies/sim_stiffening_to_real/findings.json")

HEADLINE_FIGURES = (  # (name under reports/figures, caption): one per question of the glance
    ("table1_ratios.png", "Table I: our ratios with their 95 % intervals (dots) beside the paper's (crosses)."),
    ("real_mse_vs_nec.png", "Fig. 6b's form: force MSE against n_EC on unseen real textiles, one dot per textile; "
                            "dashed: each model at n_EC = 1."),
    ("pull_violation_efficiency.png", "Force-limited pulling: violation rate against median efficiency, the targets "
                                      "dotted."),
    ("sim_to_real_mse_vs_nec.png", "Sim-to-real: force MSE against n_EC of the models trained on simulated (solid) and "
                                   "on real (dashed) textiles, tested on real textiles (left) and simulated ones (right)."),
)


def read_record(path: Path, remedy: str) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise DataError(f"{path}: unreadable ({error}); {remedy}") from None


def run(params_path: Path, real_results: Path, sim_results: Path, sim_forecasts: Path, pull_headline: Path,
        sim_to_real: Path, out: Path, findings: list[Path] = ()) -> tuple[dict, dict]:
    params = load_params(params_path)
    headline = read_record(pull_headline, "run the pull stage (dvc repro)")
    transfer = read_record(sim_to_real, "run the sim_to_real stage (dvc repro)")
    remove_stale_temporaries(out, out / "figures")
    alpha, margin = params.verdicts.alpha, params.verdicts.margin_ratio
    summary = real.write_report(real_results, out, params.train_real.splits, params.train_real.models,
                                params.train_real.n_ec, params.train_real.seeds_of, alpha, margin)
    table = sim.write_report(sim_results, sim_forecasts, out, params.train_sim.variants, params.train_sim.seeds,
                             params.simulate.n_actions, alpha, margin)
    figures = []
    for source, name, caption in COPIED_FIGURES:
        if not Path(source).is_file():
            raise ElasticContextError(f"{source}: missing (run its stage: dvc repro)")
        with atomic_path(out / "figures" / name) as tmp:
            shutil.copyfile(source, tmp)
        figures.append((caption, out / "figures" / name))
    record = glance.provenance(params.report.profile, mlflow_runs.git_commit()[:7], mlflow_runs.git_commit_date(),
                               machine.cpu_description(),
                               table, summary, params.train_sim.variants, params.train_sim.seeds,
                               params.train_real.stitch_folds)
    findings = {str(file): read_record(file, "run its study's verdict (its README.md: Rerun)") for file in findings}
    rows = (glance.sim_rows(table) + glance.real_rows(summary) + glance.pull_rows(headline)
            + glance.sim_to_real_rows(transfer)
            + [row for file, finding in findings.items() for row in glance.findings_rows(finding, file)])
    glance.write(out, rows, record, glance.answers(rows, summary, transfer.get("brief", [])),
                 glance.mse_columns(summary, transfer), glance.caveats(table, record, headline))
    html.write_index(out / "index.html", "Elastic Context: results at a glance", "Below: every table and figure of "
                     "this pipeline run, produced by `dvc repro` (see README.md).", out / "glance.md",
                     [(caption, out / "figures" / name) for name, caption in HEADLINE_FIGURES],
                     [out / "table1.md", out / "real_nec.md", out / "pull.md", out / "sim_to_real.md"], figures)
    return summary, table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_path_options(parser, params="params.yaml", real_results_dir="results/train_real",
                     sim_results_dir="results/train_sim", sim_forecasts_dir="results/train_sim_forecasts",
                     pull_headline="reports/pull_headline.json", sim_to_real="reports/sim_to_real.json", out="reports")
    parser.add_argument("--findings", type=Path, nargs="*", default=[Path(file) for file in FINDINGS],
                        help="studies' findings.json to show beyond the paper (none: --findings with no path)")

    def work(args) -> str:
        summary, table = run(args.params, args.real_results_dir, args.sim_results_dir, args.sim_forecasts_dir,
                             args.pull_headline, args.sim_to_real, args.out, args.findings)
        n_ecs = len(next(iter(summary.values()))["rows"])
        return (f"report: {len(summary)} split families × {n_ecs} n_EC values → {args.out}/real_nec.md; "
                f"{len(table['rows'])} GNN variants → {args.out}/table1.md; {args.out}/index.html")

    return stage_main("report", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
