"""Stage pull: force-limited pulling planned on the trained models' forecasts → reports/pull.md,
pull.json (declared metrics), pull_detail.json, figures/pull_violation_efficiency.png.

Simulated textiles: every train_sim variant and seed, its margin calibrated cross-conformally on
the forecasts the variant's runs already made of textiles they never trained on (validation
textiles, and the other seeds' test textiles: evaluation/pulling.py), judged on its unseen test
textiles. Real textiles: the stitch
split's train_real models and the monotone cubic, uncalibrated and, where train_real calibrated the
runs, with per-seed margins from their calibration pulls (an inner cross-validation over each run's
training textiles; for the cubic its training textiles as they are), each with and without the
range guard. planning.py and evaluation/pulling.py hold the rules; reports/pulling.py the words. Each training run's MLflow record
gets its own share of the plans as metrics `pull/<plan>/violation_rate` and `pull/<plan>/efficiency`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# first: in a stage's own process it holds the cyclic collector until the imports below are done (stages/entry.py)
from elastic_context.stages.entry import add_path_options, stage_main

from elastic_context.tracking import mlflow_runs
from elastic_context.stats import verdicts
from elastic_context.config import load_params
from elastic_context.data.real_dataset import read_dataset
from elastic_context.data.sim_graphs import load_textiles
from elastic_context.io import remove_stale_temporaries, write_json_atomic, write_text_atomic
from elastic_context.plots.pulling import plot_violation_efficiency
from elastic_context.evaluation import pulling, rollouts
from elastic_context.reports import pulling as pull_report
from elastic_context.training.records import read_run_detail
from elastic_context.training.real import load_model as load_real_model

REAL_SPLIT = "stitch"  # the split family of the n_EC table
FIGURE = "figures/pull_violation_efficiency.png"


def sim_results(params, episodes: Path, models: Path) -> tuple[dict, dict]:
    cfg, pull = params.train_sim, params.pull
    textiles = load_textiles(episodes)
    limits = rollouts.sim_limits(textiles, cfg.seeds, cfg.folds, cfg.val_textiles, pull.limit_percentiles, pull.sim_limits_n)
    results, calibration = {}, {}
    for variant in cfg.variants:
        validation, test = rollouts.sim_pulls(textiles, models, variant, cfg.seeds, cfg.folds, cfg.val_textiles,
                                             params.simulate.a_max_m)
        by_seed = pulling.cross_calibration(validation, test)
        results[variant] = pulling.evaluate_model(by_seed, test, limits, list(pull.alphas),
                                                  textile_calibration=pulling.sim_textile_calibration(test, cfg.folds))
        calibration[variant] = {seed: [{"seed": p.seed, "textile": p.textile, "forecast_n": p.forecast.tolist(),
                                        "true_n": p.truth.tolist()} for p in pulls] for seed, pulls in by_seed.items()}
    return results, {"limits_n": limits, "calibration": calibration}


def calibration_sources(params) -> str:
    cfg = params.train_sim
    return (f"the forecasts its {len(cfg.seeds)} runs made of textiles they never trained on (each run's "
            f"{cfg.val_textiles} validation textiles and its test textiles), less those of the textiles the seed "
            "is tested on: cross-conformal, no extra training")


def real_results(params, dataset: Path, models: Path, runs: Path) -> dict:
    """Per real model (the learned ones and the monotone cubic) and n_EC: its plans on the stitch
    split's unseen test pulls, uncalibrated and, where the runs hold calibration pulls, calibrated
    per seed, each with and without the range guard (docs/pulling.md)."""
    cfg, alphas = params.train_real, list(params.pull.alphas)
    textiles, meta = read_dataset(dataset)
    sigma_max = float(meta["sigma_max"])
    details = {(model, n_ec, seed): read_run_detail(runs / REAL_SPLIT / model / str(n_ec) / f"{seed}.json")
               for model in cfg.models for n_ec in cfg.n_ec for seed in cfg.seeds}
    first = cfg.models[0]
    train_ids = {seed: details[first, cfg.n_ec[0], seed]["train_textiles"] for seed in cfg.seeds}
    limits = pulling.real_limits(textiles, train_ids, params.pull.limit_percentiles)
    results: dict[str, dict[int, dict]] = {}
    for n_ec in cfg.n_ec:
        test_ids = {seed: details[first, n_ec, seed]["test_textiles"] for seed in cfg.seeds}
        calibrated = cfg.inner_folds(REAL_SPLIT, n_ec) > 0
        for model in cfg.models:
            test, calibration = [], {}
            for seed in cfg.seeds:
                forecaster, payload = load_real_model(models / REAL_SPLIT / model / str(n_ec) / f"{seed}.pt")
                test += pulling.real_pulls(forecaster.predict, textiles, test_ids[seed], seed,
                                           pulling.forecaster_range(forecaster))
                if calibrated:
                    calibration[seed] = pulling.stored_calibration(payload, seed)
            results.setdefault(model, {})[n_ec] = pulling.evaluate_model(
                calibration, test, limits, alphas if calibrated else [], guard=True,
                textile_calibration={seed: pulling.first_context(pulls) for seed, pulls in calibration.items()})
        if n_ec > 0:  # the no-learning reference: every training textile calibrates it as it is
            cubic = pulling.cubic_predictor(n_ec, sigma_max)
            test = [p for seed in cfg.seeds for p in pulling.real_pulls(cubic, textiles, test_ids[seed], seed)]
            calibration = ({seed: pulling.reference_calibration(cubic, textiles, train_ids[seed], seed,
                                                                 cfg.calibration_contexts) for seed in cfg.seeds}
                           if calibrated else {})
            results.setdefault(pulling.CUBIC, {})[n_ec] = pulling.evaluate_model(
                calibration, test, limits, alphas if calibrated else [], guard=True,
                textile_calibration={seed: pulling.first_context(pulls) for seed, pulls in calibration.items()})
    return results


def real_calibration_sources(params) -> str:
    cfg = params.train_real
    return (f"the run's calibration pulls: for the learned models an inner cross-validation over its training "
            f"textiles ({cfg.calibration_folds} folds stratified by stitch, each held-out textile forecast by a model "
            "trained like the run's on the others), for the monotone cubic every training textile as it is (no fit); "
            + ("every ordered pair of a textile's trials is a pull" if cfg.calibration_contexts == "every"
               else "a textile's first trial is the context of its pulls"))


def log_to_runs(sim: dict, real: dict, params, records: Path) -> int:
    """Each training run's share of the plans as MLflow metrics of that run (the one its record in
    results/mlflow_runs/ names: `mlflow_runs.find_run`), where that run belongs to the same DVC
    experiment as this stage (a queued experiment that retrained nothing holds the workspace's
    records, whose runs are not its own); returns how many runs were given theirs."""
    from mlflow.tracking import MlflowClient
    from mlflow.entities import Metric

    client, stamp, logged = MlflowClient(tracking_uri=mlflow_runs.tracking_uri()), mlflow_runs.now_ms(), 0
    targets = [(records / "train_sim" / variant / f"{seed}.json", pulling.per_run(sim[variant], seed))
               for variant in sim for seed in params.train_sim.seeds]
    targets += [(records / "train_real" / REAL_SPLIT / model / str(n_ec) / f"{seed}.json", pulling.per_run(by_nec[n_ec], seed))
                for model, by_nec in real.items() if model in params.train_real.models for n_ec in by_nec
                for seed in params.train_real.seeds]
    for record, metrics in targets:
        run = mlflow_runs.find_run(client, read_run_detail(record), this_experiment_only=True)
        if run is None:
            continue
        client.log_batch(run.info.run_id, metrics=[Metric(name, value, stamp, 0) for name, value in metrics.items()])
        logged += 1
    return logged


def run(params_path: Path, episodes: Path, sim_models: Path, dataset: Path, real_models: Path, real_runs: Path,
        records: Path, out: Path) -> dict:
    params = load_params(params_path)
    mlflow_runs.open_experiment(mlflow_runs.STAGE_EXPERIMENTS["train_sim"])  # fail before any work if unreachable
    remove_stale_temporaries(out, out / "figures")
    sim, sim_extra = sim_results(params, episodes, sim_models)
    real = real_results(params, dataset, real_models, real_runs)
    log_to_runs(sim, real, params, records)
    pull, alpha = params.pull, params.verdicts.alpha
    declared_sim = pulling.declared(sim)
    declared_real = {model: {f"nec{n}": pulling.declared({model: by_nec[n]})[model] for n in by_nec}
                     for model, by_nec in real.items()}
    lines = ["## Force-limited pulling", "",
             "How far may a robot pull an unseen textile so that the force stays under a limit F_lim? The plan stops "
             "at the last action whose forecast force, and every one before it, stays ≤ F_lim − δ; the truth "
             "decides: a *violation* when a true force at or before the stop exceeds F_lim, else the *efficiency* "
             "a*/a_opt against the furthest safe stop. δ is a conformal margin: cross-conformal on the simulated "
             "textiles, split conformal over an inner cross-validation on the real ones (docs/pulling.md).", "",
             "In brief:", "",
             *pull_report.brief(sim, real, pull.alphas, pull.target_violation_rate, pull.target_efficiency,
                                pull.real_n_ec_shown, pull.real_target_violation_rate, pull.real_target_efficiency,
                                alpha=alpha), "",
             *pull_report.sim_markdown(sim, pull.alphas, pull.target_violation_rate, pull.target_efficiency,
                                   calibrated_on=calibration_sources(params), alpha=alpha), "",
             f"![violation rate against median efficiency]({FIGURE})", "",
             *pull_report.real_markdown(real, pull.real_n_ec_shown, pull.alphas, pull.real_target_violation_rate,
                                    pull.real_target_efficiency, real_calibration_sources(params), alpha), "",
             *guarantees(sim, real, params), ""]
    write_text_atomic(out / "pull.md", "\n".join(lines))
    first_limit = next(iter(next(iter(sim.values())).values()))
    labels = {key: pull_report.plan_label(key, first_limit) for key in first_limit}
    real_panel = {}
    for model, by_nec in real.items():
        for n_ec in pull.real_n_ec_shown:
            if n_ec in by_nec:
                key = pulling.real_headline_key(next(iter(by_nec[n_ec].values())), pull.alphas)
                real_panel.setdefault(model, {})[f"n_EC = {n_ec}"] = declared_real[model][f"nec{n_ec}"][key]
    sim_title, real_title = "simulated textiles (unseen), margins calibrated", "real textiles (unseen), calibrated, range guard"
    plot_violation_efficiency(out / FIGURE, {sim_title: declared_sim, real_title: real_panel}, labels,
                              {sim_title: (pull.target_violation_rate, pull.target_efficiency),
                               real_title: (pull.real_target_violation_rate, pull.real_target_efficiency)})
    write_json_atomic(out / "pull_detail.json", pulling.json_ready({"sim": sim, **sim_extra, "real": real}))
    metrics = {"sim": declared_sim, "real": declared_real}
    write_json_atomic(out / "pull.json", metrics)
    write_json_atomic(out / "pull_headline.json", headline_record(sim, real, params))
    return metrics


def guarantees(sim: dict, real: dict, params) -> list[str]:
    """The two guarantees side by side on the same plans, and what each setting's textile count promises."""
    pull, alpha = params.pull, params.verdicts.alpha
    shown = [n for n in pull.real_n_ec_shown if n in real.get(pulling.LEARNED, {})]
    rows_of = [(f"{variant} (simulated)", by_limit, "") for variant, by_limit in sim.items()]
    rows_of += [(f"{model}, n_EC = {n_ec} (real)", real[model][n_ec], pulling.GUARDED)
                for n_ec in shown for model in real if n_ec in real[model]]
    bar_of = lambda label: pull.target_efficiency if label.endswith("(simulated)") else pull.real_target_efficiency  # noqa: E731
    settings = []
    shown_sim = "ec1" if "ec1" in sim else next(iter(sim), None)
    sim_facts = pulling.textile_facts(sim[shown_sim], pull.alphas, pull.target_efficiency, alpha) if sim else None
    if sim_facts:
        settings.append(("simulated textiles (cross-conformal: the guarantee is twice the level)",
                         sim_facts.calibration_textiles, f" (cross-conformal: {200 * sim_facts.level:.3g} %)",
                         f"{shown_sim}: {pull_report.pct(sim_facts.efficiency.median)}"))
    by_nec = {n: pulling.textile_facts(real[pulling.LEARNED][n], pull.alphas, pull.real_target_efficiency, alpha,
                                       guarded=True) for n in shown}
    real_facts = next((f for f in by_nec.values() if f is not None), None)
    if real_facts:
        m = real_facts.calibration_textiles
        every = real_facts.rate.textiles  # the distinct test textiles: every real textile, over one fold repetition
        measured = ", ".join(f"{pulling.LEARNED} n_EC {n}: {pull_report.pct(f.efficiency.median)}"
                             for n, f in by_nec.items() if f is not None)
        held_out = params.train_real.stretch_test_textiles
        settings += [(f"real textiles, the {REAL_SPLIT} split (a run's training textiles)", m, "", measured),
                     (f"real textiles, the stretch split ({every - held_out} training textiles)", every - held_out, "",
                      "not calibrated (train_real.calibrated_splits)"),
                     (f"real textiles, leave one out over the {every}", every - 1, "", "not run")]
    return [*pull_report.guarantees_markdown(rows_of, pull.alphas, bar_of, alpha), "",
            *pull_report.promise_table(settings, min(pull.alphas))]


def headline_record(sim: dict, real: dict, params) -> dict:
    """The verdicts the results at a glance state (reports/glance.md): the simulated headline plan of
    ec1, and ec_curve's at each real n_EC shown, each its violation rate and efficiency verdict."""
    pull, alpha = params.pull, params.verdicts.alpha
    record = {}
    if "ec1" in sim and "baseline" in sim:
        facts = pulling.headline(sim, "ec1", "baseline", pull.alphas, pull.target_violation_rate,
                                 pull.target_efficiency, alpha)
        record["sim"] = {"model": "ec1", "plan": facts.key, "violation_rate": facts.rate.violations / facts.rate.plans,
                         "rate": verdicts.as_json(facts.rate), "efficiency": verdicts.as_json(facts.efficiency)}
    shown = [n for n in pull.real_n_ec_shown if n in real.get(pulling.LEARNED, {})]
    facts = pulling.real_facts(real, shown, pull.alphas, pull.real_target_violation_rate, pull.real_target_efficiency,
                               alpha) if shown else []
    record["real"] = {f"nec{f.n_ec}": {"model": pulling.LEARNED, "n_ec": f.n_ec, "plan": f.key,
                                       "violation_rate": f.rate.violations / f.rate.plans,
                                       "rate": verdicts.as_json(f.rate), "efficiency": verdicts.as_json(f.efficiency)}
                      for f in facts}
    # the textile-level plans: a promise about the next textile (docs/pulling.md)
    textile = {}
    if "ec1" in sim:
        textile["sim"] = pulling.textile_facts(sim["ec1"], pull.alphas, pull.target_efficiency, alpha)
    for n_ec in shown:
        textile[f"real/nec{n_ec}"] = pulling.textile_facts(real[pulling.LEARNED][n_ec], pull.alphas,
                                                          pull.real_target_efficiency, alpha, guarded=True)
    for where, f in textile.items():
        if f is not None:
            side, _, key = where.partition("/")
            target = record[side][key] if key else record[side]
            target["textile"] = {"plan": f.key, "level": f.level, "calibration_textiles": f.calibration_textiles,
                                 "rate": verdicts.as_json(f.rate), "plans": verdicts.as_json(f.plans),
                                 "efficiency": verdicts.as_json(f.efficiency)}
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_path_options(parser, params="params.yaml", episodes="data/sim/episodes", sim_models="data/models/sim",
                     dataset="data/real/dataset.h5", real_models="data/models/real",
                     real_results="results/train_real", out="reports")
    parser.add_argument("--mlflow-runs", type=Path, default=Path("results/mlflow_runs"),
                        help="the training runs' MLflow records: each run gets its share of the plans as metrics")

    def work(args) -> str:
        metrics = run(args.params, args.episodes, args.sim_models, args.dataset, args.real_models,
                      args.real_results, args.mlflow_runs, args.out)
        return f"pull: {len(metrics['sim'])} GNN variants, {len(metrics['real'])} real models → {args.out}/pull.md"

    return stage_main("pull", parser, argv, work)


if __name__ == "__main__":
    sys.exit(main())
