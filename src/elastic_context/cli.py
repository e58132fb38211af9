"""The `elastic-context` command line: one entry point, one subcommand per user task.

Errors a user can fix (bad file, bad value: an `ElasticContextError`) end with one line on stderr
and exit code 2; nothing is printed on stdout then.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from elastic_context.errors import ConfigError, DataError, ElasticContextError

EXIT_USAGE = 2


def read_force_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a recording with header `extension_m,force_n`; returns (extension [m], force [N])."""
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            header = [name.strip() for name in (reader.fieldnames or [])]
            missing = {"extension_m", "force_n"} - set(header)
            if missing:
                raise DataError(f"{path}: header must contain extension_m,force_n; missing {', '.join(sorted(missing))}")
            reader.fieldnames = header
            extension, force = [], []
            for line_number, row in enumerate(reader, start=2):
                try:
                    extension.append(float(row["extension_m"]))
                    force.append(float(row["force_n"]))
                except (TypeError, ValueError):
                    raise DataError(f"{path}:{line_number}: not a number in extension_m/force_n: {row}") from None
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a text CSV file") from None
    return np.asarray(extension), np.asarray(force)


def _cmd_ec(args: argparse.Namespace) -> int:
    from elastic_context import ec  # SciPy's signal module: a second of import that other commands skip

    extension, force = read_force_csv(Path(args.file))
    try:
        if args.smooth_window > 0:
            force = ec.smooth(force, window=args.smooth_window, polyorder=3)
        strain, stress = ec.stress_strain(force, extension, l0=args.l0, area=args.area)
        vector = ec.elastic_context(strain, stress, n_ec=args.n_ec, sigma_max=args.sigma_max)
    except ValueError as error:
        raise DataError(f"{args.file}: {error}") from None
    print(json.dumps({"n_ec": args.n_ec, "sigma_max": args.sigma_max, "ec": vector.tolist(), "units": "Pa"}))
    return 0


def _real_config(args: argparse.Namespace):
    """(settings, the line that says which values they are): the `real:` settings the pipeline cleans
    with (--params, default params.yaml where it exists), with the command's flags over them. The
    line goes to stderr once the command has succeeded, so that an error stays one line."""
    from elastic_context.config import DEFAULT_PARAMS, RealConfig, load_params

    path = Path(args.params) if args.params else DEFAULT_PARAMS
    if args.params or path.is_file():
        base, origin = load_params(path).real, str(path)
    else:
        base, origin = RealConfig(), "the built-in defaults (no params.yaml here)"
    overrides = {}
    if args.sigma_max is not None:
        overrides["sigma_max"] = args.sigma_max
    if args.keep_conditioning:
        overrides["exclude_conditioning"] = False
    cfg = base.model_copy(update={"source_dir": str(args.dir), **overrides})
    used = ", ".join(f"{key}={value}" for key, value in cfg.model_dump().items() if key != "source_dir")
    changed = f"; from flags: {', '.join(sorted(overrides))}" if overrides else ""
    return cfg, f"real {args.real_command}: real settings from {origin}{changed}: {used}"


def _load_real(directory: Path, cfg):
    from elastic_context.data import real

    return real.load_directory(directory, cfg)


MOST = 0.5  # "most of a recording": the share of its frames beyond a model's training range that warns


def _frame_u(textile, n_ec: int, sigma_max: float) -> np.ndarray:
    """u of every test frame of a textile (context: its first trial), as the models are scored."""
    from elastic_context.data import real_samples as rs

    context, targets, _ = rs.test_pairs(textile)
    return np.concatenate([rs.relative_strain(t.step_strain, context, n_ec, sigma_max) for t in targets])


def _relative_strain_ranges(textiles, sigma_max: float) -> dict[str, list[float]]:
    """Per textile: [min, max] of u = ε/ε(σ_max) over its test frames (the same for every n_EC ≥ 1)."""
    ranges = {}
    for textile in textiles:
        u = _frame_u(textile, 1, sigma_max)
        ranges[textile.sample_id] = [float(u.min()), float(u.max())]
    return ranges


def _warn_beyond(beyond: dict[str, dict[str, float]], ranges: dict[str, list[float]]) -> None:
    """One line on stderr per textile most of whose frames lie beyond the training range of the
    models that read an EC (`beyond`: textile → {"<model> n_EC=<n>": fraction, mean over seeds};
    n_EC = 0 models, whose range is in strain, do not warn)."""
    for textile, all_fractions in beyond.items():
        fractions = {name: share for name, share in all_fractions.items() if not name.endswith(" n_EC=0")}
        worst = max(fractions, key=fractions.get, default=None)
        if worst is not None and fractions[worst] > MOST:
            print(f"warning: {textile}: {fractions[worst]:.0%} of its frames lie beyond the training range of the "
                  f"{worst} models (u up to {ranges[textile][1]:.2f}); their forecasts there extrapolate",
                  file=sys.stderr)


def _cmd_real_inspect(args: argparse.Namespace) -> int:
    from elastic_context.data import real

    cfg, settings = _real_config(args)
    result = _load_real(Path(args.dir), cfg)
    summary = real.json_ready(real.summarize(result))
    ranges = _relative_strain_ranges(result.textiles, cfg.sigma_max)
    beyond = _beyond_fractions(result.textiles, args.models) if args.models else {}
    for textile in summary["textiles"]:
        textile["relative_strain_range"] = ranges[textile["sample_id"]]
        if args.models:
            textile["beyond_training_range"] = beyond[textile["sample_id"]]
    print(json.dumps(summary, indent=2))
    print(settings, file=sys.stderr)
    _warn_beyond(beyond, ranges)
    return 0


def _beyond_fractions(textiles, models_dir: str) -> dict[str, dict[str, float]]:
    """Per textile and saved (split, model, n_EC): the share of its test frames beyond the models'
    training range, mean over the saved seeds (each split's models apart: their ranges differ)."""
    shares: dict[str, dict[str, list[float]]] = {t.sample_id: {} for t in textiles}
    for forecaster, meta in _load_models(models_dir):
        for textile_id, share in _model_beyond_fraction(forecaster, textiles).items():
            shares[textile_id].setdefault(f"{meta['split']} {forecaster.model} n_EC={forecaster.n_ec}", []).append(share)
    return {t: {name: float(np.mean(values)) for name, values in sorted(f.items())} for t, f in shares.items()}


def _model_beyond_fraction(forecaster, textiles) -> dict[str, float]:
    """Per textile: the share of its test frames beyond the forecaster's training range."""
    u_max = forecaster.train_range[1]
    return {t.sample_id: float(np.mean(_frame_u(t, forecaster.n_ec, forecaster.sigma_max) > u_max)) for t in textiles}


def _load_models(models_dir: str):
    """(forecaster, payload) of every saved train_real model under models_dir."""
    from elastic_context.training.real import load_model

    for path in _saved_models(models_dir, "*/*/*/*.pt", "train_real"):
        yield load_model(path)  # a file that is not a model of this version: DataError naming it


def _seen_and_unseen(runs: list[tuple[dict[str, dict[str, float]], set[str]]], **extra) -> dict:
    """One saved model per entry of `runs`: (its scores per textile id → {metric: value}, the ids it
    was trained on). A textile is *seen* by a model when it was among that model's training
    textiles; `unseen` aggregates only the (model, textile) pairs that were not, so it is the one
    number to read as generalisation."""
    metrics = sorted(next(iter(runs[0][0].values())))

    def aggregate(pairs: list[dict[str, float]]) -> dict | None:
        if not pairs:
            return None
        return {**{f"{m}_mean": float(np.mean([p[m] for p in pairs])) for m in metrics}, "pairs": len(pairs)}

    textiles = list(runs[0][0])
    return {
        "models": len(runs),
        "unseen": aggregate([s[t] for s, seen in runs for t in s if t not in seen]),
        "seen": aggregate([s[t] for s, seen in runs for t in s if t in seen]),
        "per_textile": {t: {**{f"{m}_mean": float(np.mean([s[t][m] for s, _ in runs])) for m in metrics},
                            "seen_in_training_by": sum(t in seen for _, seen in runs)} for t in textiles},
        **extra,
    }


def _saved_models(directory: str, pattern: str, stage: str) -> list[Path]:
    paths = sorted(Path(directory).glob(pattern))
    if not paths:
        raise DataError(f"{directory}: no trained models ({pattern.replace('*', '<…>')}); run `dvc repro {stage}` first")
    return paths


def _cmd_real_evaluate(args: argparse.Namespace) -> int:
    """Scores every saved real-world model on DIR, each split's models apart (split → model → n_EC),
    seen and unseen textiles apart (`_seen_and_unseen`), with the share of each textile's frames
    beyond the models' training range."""
    from elastic_context.data import real_samples as rs

    args.dir = args.data_dir
    cfg, settings = _real_config(args)
    result = _load_real(Path(args.data_dir), cfg)
    runs: dict[tuple[str, int], list] = {}
    for forecaster, meta in _load_models(args.models):
        scores = rs.per_textile_mse(result.textiles, lambda x, c, t: forecaster.predict(x, c, t.step_strain))
        beyond = _model_beyond_fraction(forecaster, result.textiles)
        runs.setdefault((meta["split"], forecaster.model, forecaster.n_ec), []).append(
            ({tid: {"mse": value, "beyond_fraction": beyond[tid]} for tid, value in scores.items()},
             set(meta["train_textiles"])))
    same_trial = [t.sample_id for t in result.textiles if rs.test_pairs(t)[2]]
    ranges = _relative_strain_ranges(result.textiles, cfg.sigma_max)
    output: dict[str, dict] = {}
    beyond_by_textile: dict[str, dict[str, float]] = {t: {} for t in ranges}
    for (split, model, n_ec), seeds in sorted(runs.items()):
        scored = _seen_and_unseen(seeds, same_trial_context=same_trial)
        for textile, values in scored["per_textile"].items():
            values["relative_strain_range"] = ranges[textile]
            values["mostly_beyond_training_range"] = values["beyond_fraction_mean"] > MOST
            beyond_by_textile[textile][f"{split} {model} n_EC={n_ec}"] = values["beyond_fraction_mean"]
        output.setdefault(split, {}).setdefault(model, {})[str(n_ec)] = scored
    print(json.dumps(output, indent=2))
    print(settings, file=sys.stderr)
    _warn_beyond(beyond_by_textile, ranges)
    return 0


def _cmd_sim_evaluate(args: argparse.Namespace) -> int:
    """Rolls out every saved EC-GNN (variant/seed) on every episode in DIR, seen and unseen textiles apart."""
    from elastic_context.data.sim_graphs import load_textiles
    from elastic_context.training.sim import load_model, rollout_errors

    textiles = load_textiles(args.episodes)
    runs: dict[str, list] = {}
    for path in _saved_models(args.models, "*/*.pt", "train_sim"):
        module, meta = load_model(path)  # a file that is not a model of this version: DataError naming it
        if not np.array_equal(module.edge_index.numpy(), textiles[0].edges):
            raise DataError(f"{path}: trained on another mesh than the episodes in {args.episodes} "
                            "(simulate.n_coarse); simulate these episodes with the model's params")
        force, graph, _ = rollout_errors(module, textiles, meta["variant"])
        scores = {f"{t.k:g}": {"force_mse": float(f), "graph_mse": float(g)} for t, f, g in zip(textiles, force, graph)}
        runs.setdefault(meta["variant"], []).append((scores, {f"{k:g}" for k in meta["train_ks"]}))
    output = {variant: _seen_and_unseen(seeds, units={"force_mse": "N^2", "graph_mse": "m^2"})
              for variant, seeds in runs.items()}
    print(json.dumps(output, indent=2))
    return 0


def _calibration_margin(path: Path, variant: str, seed: int, limit: float, alpha: float) -> tuple[float, int]:
    """(δ, pulls) at `limit` and `alpha` from the calibration pulls the pull stage stored for run
    (variant, seed) (reports/pull_detail.json)."""
    from elastic_context import planning

    if not path.is_file():
        raise DataError(f"{path}: missing (the pull stage writes it: dvc repro pull); or plan with --margin")
    pulls = json.loads(path.read_text(encoding="utf-8")).get("calibration", {}).get(variant, {}).get(str(seed))
    if not pulls:
        raise DataError(f"{path}: no calibration pulls of variant {variant!r}, seed {seed}")
    scores = [planning.margin_score(np.array(p["forecast_n"]), np.array(p["true_n"]), limit) for p in pulls]
    return planning.calibrated_margin(scores, alpha), len(pulls)


def _plan_output(forecast, truth, actions, limit: float, margin: float, unit: str, reach: int | None = None) -> dict:
    from elastic_context import planning

    outcome = planning.judge(forecast, truth, actions, limit, margin, reach)
    stop = outcome.stop
    return {"stop_actions": stop, f"stop_{unit}": float(actions[stop - 1]) if stop else 0.0,
            "forecast_n": [round(float(f), 4) for f in forecast],
            "judged_by_the_recorded_force": {"violation": outcome.violation, "efficiency": outcome.efficiency,
                                             f"furthest_safe_{unit}": float(actions[outcome.best - 1]) if outcome.best else 0.0}}


def _cmd_sim_plan(args: argparse.Namespace) -> int:
    """The planned stop of one saved EC-GNN on one episode under a force limit, with its margin."""
    from elastic_context.data.sim_graphs import load_textile
    from elastic_context.training.sim import load_model, rollout_many

    path = Path(args.models) / args.variant / f"{args.seed}.pt"
    if not path.is_file():
        raise DataError(f"{path}: no such model (--models DIR holds <variant>/<seed>.pt)")
    if not Path(args.episode).is_file():
        raise DataError(f"{args.episode}: no such episode file")
    module, meta = load_model(path)
    textile = load_textile(args.episode)
    if not np.array_equal(module.edge_index.numpy(), textile.edges):
        raise DataError(f"{path}: trained on another mesh than {args.episode} (simulate.n_coarse)")
    margin, pulls = ((args.margin, 0) if args.margin is not None
                     else _calibration_margin(Path(args.calibration), args.variant, args.seed, args.force_limit,
                                         args.alpha))
    _, forces = rollout_many(module, [textile], args.variant)
    displacement = np.cumsum(np.linalg.norm(textile.actions, axis=1))
    output = {"variant": args.variant, "seed": args.seed, "k": textile.k, "force_limit_n": args.force_limit,
              "margin_n": None if np.isinf(margin) else margin,  # None: the calibration pulls cannot certify alpha
              "alpha": None if args.margin is not None else args.alpha, "calibration_pulls": pulls,
              **_plan_output(forces[0], textile.force[1:], displacement, args.force_limit, margin, "displacement_m")}
    print(json.dumps(output, indent=2))
    return 0


def _real_margin(args, payload: dict, path: Path) -> tuple[float, dict]:
    """(δ, where it came from) for `real plan`: --margin as given, else split conformal at --alpha and
    the limit over the calibration pulls the model file holds."""
    from elastic_context import planning

    if args.margin is not None:
        return args.margin, {"alpha": None, "margin_from": "--margin"}
    pulls = payload["calibration_pulls"]
    if not pulls:
        raise DataError(f"{path}: holds no calibration pulls (train_real.calibrated_splits and calibrated_n_ec list "
                        "the calibrated runs); add this run to them, or plan with --margin")
    scores = [planning.margin_score(np.asarray(p["forecast_n"]), np.asarray(p["true_n"]), args.force_limit) for p in pulls]
    textiles = len({p["textile"] for p in pulls})
    return planning.calibrated_margin(scores, args.alpha), {
        "alpha": args.alpha, "calibration_pulls": len(pulls),
        "margin_from": f"split conformal over {len(pulls)} calibration pulls of {path}: an inner cross-validation "
                       f"({payload['calibration_folds']} folds) over its {textiles} training textiles"}


def _cmd_real_plan(args: argparse.Namespace) -> int:
    """The planned stop strain of one saved real-world model on every recording in DIR (its context trial
    forecasting each other trial) under a force limit, with the margin calibrated on the model's own
    calibration pulls (or --margin) and the range guard (unless --no-range-guard)."""
    from elastic_context import planning
    from elastic_context.data import real_samples as rs
    from elastic_context.evaluation import pulling
    from elastic_context.training.real import load_model

    if not 0 < args.alpha < 1:
        raise ConfigError(f"--alpha: {args.alpha!r} is not allowed; allowed: a rate strictly between 0 and 1")
    path = Path(args.models) / args.split / args.model / str(args.n_ec) / f"{args.seed}.pt"
    if not path.is_file():
        raise DataError(f"{path}: no such model (--models DIR holds <split>/<model>/<n_ec>/<seed>.pt)")
    forecaster, payload = load_model(path)
    margin, source = _real_margin(args, payload, path)
    args.dir = args.data_dir
    cfg, settings = _real_config(args)
    result = _load_real(Path(args.data_dir), cfg)
    range_of = pulling.forecaster_range(forecaster)
    plans = {}
    for textile in result.textiles:
        context, targets, _ = rs.test_pairs(textile)
        for target in targets:
            forecast = forecaster.predict(textile, context, target.step_strain)
            reach = pulling.reach_of(*range_of(context, target.step_strain))
            plan = _plan_output(forecast, target.step_force, target.step_strain, args.force_limit, margin, "strain",
                                None if args.no_range_guard else reach)
            plan["range_edge_strain"] = float(target.step_strain[reach - 1]) if reach else 0.0
            plan["stopped_at_range_edge"] = (not args.no_range_guard
                                             and plan["stop_actions"] < planning.planned_stop(forecast, args.force_limit, margin))
            plans[f"{textile.sample_id} / {target.name}"] = plan
    guard = "off" if args.no_range_guard else f"on: no plan goes past u = {forecaster.train_range[1]:.3f}, the largest u the model trained on"
    print(json.dumps({"model": args.model, "n_ec": args.n_ec, "seed": args.seed, "split": args.split,
                      "force_limit_n": args.force_limit, "margin_n": None if np.isinf(margin) else margin, **source,
                      "range_guard": guard, "plans": plans}, indent=2))
    margin_text = "∞ (the calibration pulls cannot certify α: the plans never pull)" if np.isinf(margin) else f"{margin:.3f} N"
    print(f"real plan: margin δ = {margin_text}" + (f" at α = {args.alpha:g}" if source["alpha"] else "")
          + f", from {source['margin_from']}; range guard {guard}", file=sys.stderr)
    print(settings, file=sys.stderr)
    return 0


def _override_argument(dotted: str, value) -> str:
    """One `dvc exp run -S` value in Hydra's override syntax, without spaces (safe to word-split)."""
    if isinstance(value, list):
        return f"{dotted}=[{','.join(str(v) for v in value)}]"
    if isinstance(value, bool):
        return f"{dotted}={str(value).lower()}"
    return f"{dotted}={value}"


def _cmd_profile(args: argparse.Namespace) -> int:
    import yaml

    from elastic_context.config import profile_overrides, profile_params
    from elastic_context.io import write_text_atomic

    merged, _validated = profile_params(args.name, args.params, args.profiles_dir)
    overrides = profile_overrides(args.name, args.profiles_dir)
    if args.write:
        header = f"# params.yaml with profile {args.name!r} applied (elastic-context profile {args.name} --write)\n"
        write_text_atomic(Path(args.write), header + yaml.safe_dump(merged, sort_keys=False))
        return 0
    for dotted, value in overrides.items():
        print(f"-S {_override_argument(dotted, value)}")
    return 0


def _cmd_check_params(args: argparse.Namespace) -> int:
    """Validate params.yaml with `dvc exp run -S` overrides applied, as the stages will read it:
    run before DVC starts (make repro, make exp), so a bad value deletes no output."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from elastic_context.config import apply_overrides, load_raw_params, parse_params

    overrides = {}
    for text in args.set or []:
        try:
            (override,) = OverridesParser.create().parse_overrides([text])
        except Exception as error:  # noqa: BLE001 — Hydra's grammar errors name the text
            raise ConfigError(f"-S {text}: not a `key=value` override ({str(error).splitlines()[0]})") from None
        key = override.key_or_group
        if "." not in key:
            raise ConfigError(f"-S {text}: {key!r} is not allowed; allowed: section.key")
        overrides[key] = override.value()
    params = parse_params(apply_overrides(load_raw_params(args.params), overrides))
    if args.get:
        section, key = args.get.split(".", 1) if "." in args.get else (args.get, "")
        if section not in type(params).model_fields or key not in type(getattr(params, section)).model_fields:
            raise ConfigError(f"--get {args.get}: no such params key")
        print(getattr(getattr(params, section), key))
    return 0


def training_view_url(base_url: str, experiment_id: str) -> str:
    """An experiment's page in MLflow 3's model-training view: its runs with their metric charts.
    The UI's own default is the GenAI view (traces), kept per browser; the query selects the other."""
    return f"{base_url.rstrip('/')}/#/experiments/{experiment_id}/runs?workflowType=machine_learning&compareRunsMode=CHART"


def _project_experiments(store: str | None):
    """(MLflow client, [(name, experiment)] of the training stages' experiments that exist, the store's URI)."""
    from mlflow.tracking import MlflowClient

    from elastic_context.tracking import STAGE_EXPERIMENTS, tracking_uri

    uri = store or tracking_uri()
    client = MlflowClient(tracking_uri=uri)
    found = [(name, client.get_experiment_by_name(name)) for name in STAGE_EXPERIMENTS.values()]
    return client, [(name, experiment) for name, experiment in found if experiment is not None], uri


MEMBER_PASSWORD_ENV = "ELASTIC_CONTEXT_MEMBER_PASSWORD"


def _cmd_team_user(args: argparse.Namespace) -> int:
    """A team member on the shared MLflow server (mlflow_users.add_member), as the admin whose
    credentials MLFLOW_TRACKING_USERNAME / _PASSWORD hold; the new password comes from an
    environment variable, never from the command line (shell history, process lists)."""
    import os

    from elastic_context import mlflow_users, tracking

    password = os.environ.get(args.password_env)
    if not password:
        raise ConfigError(f"{args.password_env}: not set; export the new member's password in it (never on the "
                          "command line)")
    uri = args.tracking_uri or tracking.tracking_uri()
    if not uri.startswith(("http://", "https://")):
        raise ConfigError(f"--tracking-uri {uri}: not a server; users live on `mlflow server --app-name basic-auth` "
                          "(make team-server)")
    print(json.dumps(mlflow_users.add_member(uri, args.name, password, args.role), indent=2))
    return 0


def _cmd_cluster_certs(args: argparse.Namespace) -> int:
    from elastic_context import cluster_tls

    for path in cluster_tls.write_certificates(Path(args.directory), args.host).values():
        print(path)
    return 0


def _cmd_team_auth_config(args: argparse.Namespace) -> int:
    from elastic_context import mlflow_users

    print(mlflow_users.write_auth_config(Path(args.directory)))
    return 0


def _cmd_ui_urls(args: argparse.Namespace) -> int:
    _, experiments, _ = _project_experiments(args.store)
    for name, experiment in experiments:
        print(f"{name}: {training_view_url(args.base_url, experiment.experiment_id)}")
    return 0


def _cmd_runs(args: argparse.Namespace) -> int:
    """The current MLflow runs of one DVC experiment (a `dvc exp show` row), one line each."""
    client, experiments, uri = _project_experiments(args.store)
    found = 0
    for name, experiment in experiments:
        runs = client.search_runs([experiment.experiment_id], filter_string="tags.superseded = 'false'",
                                  max_results=50_000, order_by=["attributes.run_name ASC"])
        for run in runs:
            if run.data.tags.get("dvc_exp_name", "") != (args.exp or ""):
                continue
            found += 1
            url = f"{args.base_url.rstrip('/')}/#/experiments/{experiment.experiment_id}/runs/{run.info.run_id}"
            print(f"{name}\t{run.info.run_name}\t{run.info.status}\t{url}")
    if not found:
        which = f"dvc_exp_name = {args.exp!r}" if args.exp else "no dvc_exp_name (the workspace's `dvc repro`)"
        raise DataError(f"no current MLflow run with {which} in {uri}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="elastic-context", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    ec_parser = commands.add_parser(
        "ec", help="Elastic Context of a force recording (CSV with header extension_m,force_n)"
    )
    ec_parser.add_argument("file", help="CSV file with columns extension_m (m) and force_n (N)")
    ec_parser.add_argument("--n-ec", type=int, default=5, help="EC dimension (default 5)")
    ec_parser.add_argument("--sigma-max", type=float, default=3e4, help="maximum stress σ_max [Pa] (default 3e4, paper)")
    ec_parser.add_argument("--l0", type=float, default=0.18, help="initial sample length [m] (default 0.18)")
    ec_parser.add_argument("--area", type=float, default=0.18e-3, help="cross-section A0 [m²] (default 0.18e-3)")
    ec_parser.add_argument(
        "--smooth-window", type=int, default=21,
        help="Savitzky–Golay window applied to the force before the EC (cubic; 0 disables; default 21 as in the paper)",
    )
    ec_parser.set_defaults(handler=_cmd_ec)

    real_parser = commands.add_parser("real", help="real textile recordings (stitch-by-stitch HDF5 format)")
    real_commands = real_parser.add_subparsers(dest="real_command", required=True)
    inspect = real_commands.add_parser("inspect", help="JSON summary of every recording in DIR")
    inspect.add_argument("dir", help="directory of *.h5 recordings")
    inspect.add_argument("--models", help="trained models (<split>/<model>/<n_ec>/<seed>.pt): also report the share "
                                          "of each textile's frames beyond their training range")
    evaluate = real_commands.add_parser(
        "evaluate", help="evaluate the trained force models (every split, model, n_ec and seed; each split apart) on DIR; textiles a model "
                         "was trained on are marked seen and aggregated apart from the unseen ones")
    evaluate.add_argument("--data-dir", required=True, help="directory of *.h5 recordings")
    evaluate.add_argument("--models", default="data/models/real", help="trained models, <split>/<model>/<n_ec>/<seed>.pt")
    real_plan = real_commands.add_parser(
        "plan", help="how far to stretch each recording in DIR so that one trained model's forecast force stays under "
                     "a limit (its context trial forecasting each other trial), judged by the recorded force")
    real_plan.add_argument("--models", default="data/models/real", help="trained models, <split>/<model>/<n_ec>/<seed>.pt")
    real_plan.add_argument("--data-dir", required=True, help="directory of *.h5 recordings")
    real_plan.add_argument("--force-limit", type=float, required=True, help="F_lim [N]")
    real_plan.add_argument("--model", default="ec_curve", help="model (default ec_curve)")
    real_plan.add_argument("--n-ec", type=int, default=5, help="n_EC of the model (default 5)")
    real_plan.add_argument("--seed", type=int, default=0, help="seed of the model (default 0)")
    real_plan.add_argument("--split", default="stitch", help="split family of the model (default stitch)")
    real_plan.add_argument("--alpha", type=float, default=0.05,
                           help="target violation rate of the calibrated margin (default 0.05)")
    real_plan.add_argument("--margin", type=float, help="a margin δ [N] of your own instead of the calibrated one")
    real_plan.add_argument("--no-range-guard", action="store_true",
                           help="let plans go past the largest u the model trained on (default: they stop there)")
    for sub in (inspect, evaluate, real_plan):
        sub.add_argument("--params", help="params file whose `real:` settings clean the recordings, as the pipeline "
                                          "does (default: params.yaml where it exists, else the built-in defaults)")
        sub.add_argument("--sigma-max", type=float, help="σ_max [N/m] (default: real.sigma_max of the params)")
        sub.add_argument("--keep-conditioning", action="store_true",
                         help="keep video1 (default: real.exclude_conditioning of the params, which excludes it)")
    inspect.set_defaults(handler=_cmd_real_inspect)
    evaluate.set_defaults(handler=_cmd_real_evaluate)
    real_plan.set_defaults(handler=_cmd_real_plan)

    sim_parser = commands.add_parser("sim", help="simulated textiles (episodes written by the simulate stage)")
    sim_commands = sim_parser.add_subparsers(dest="sim_command", required=True)
    sim_evaluate = sim_commands.add_parser(
        "evaluate", help="roll out the trained EC-GNNs (every variant and seed) on the episodes; textiles a model was "
                         "trained on are marked seen and aggregated apart from the unseen ones")
    sim_evaluate.add_argument("--episodes", default="data/sim/episodes", help="directory of k<k>.h5 episodes")
    sim_evaluate.add_argument("--models", default="data/models/sim", help="trained models, <variant>/<seed>.pt")
    sim_evaluate.set_defaults(handler=_cmd_sim_evaluate)
    sim_plan = sim_commands.add_parser(
        "plan", help="how far to pull one episode's textile so that a trained EC-GNN's forecast force stays under a "
                     "limit, with the margin calibrated on the validation textiles (reports/pull_detail.json)")
    sim_plan.add_argument("--models", default="data/models/sim", help="trained models, <variant>/<seed>.pt")
    sim_plan.add_argument("--episode", required=True, help="an episode file, k<k>.h5")
    sim_plan.add_argument("--force-limit", type=float, required=True, help="F_lim [N]")
    sim_plan.add_argument("--variant", default="ec1", help="variant (default ec1)")
    sim_plan.add_argument("--seed", type=int, default=0, help="seed of the model (default 0)")
    sim_plan.add_argument("--alpha", type=float, default=0.1, help="target violation rate of the margin (default 0.1)")
    sim_plan.add_argument("--calibration", default="reports/pull_detail.json",
                          help="the pull stage's calibration pulls (default reports/pull_detail.json)")
    sim_plan.add_argument("--margin", type=float, help="a margin δ [N] of your own instead of the calibrated one")
    sim_plan.set_defaults(handler=_cmd_sim_plan)

    check = commands.add_parser("check-params", help="validate params.yaml (with `dvc exp run -S` values) before "
                                "DVC touches an output; one line naming the key where a value is bad")
    check.add_argument("--params", default="params.yaml", help="the params file (default params.yaml)")
    check.add_argument("-S", "--set", action="append", metavar="KEY=VALUE", help="a `dvc exp run -S` override")
    check.add_argument("--get", metavar="SECTION.KEY", help="print that key's validated value")
    check.set_defaults(handler=_cmd_check_params)

    profile = commands.add_parser(
        "profile", help="a params profile (default, paper, tiny, ...): print its `dvc exp run -S` arguments")
    profile.add_argument("name", help="profile name: default (params.yaml itself) or profiles/<name>.yaml")
    profile.add_argument("--params", default="params.yaml", help="the base params file (default params.yaml)")
    profile.add_argument("--profiles-dir", default="profiles", help="directory of profile overlays")
    profile.add_argument("--write", metavar="FILE", help="write the whole params file with the profile applied")
    profile.set_defaults(handler=_cmd_profile)

    member = commands.add_parser("team-user", help="add a team member to the shared MLflow server (basic-auth), as its "
                                                   "admin (MLFLOW_TRACKING_USERNAME/_PASSWORD)")
    member.add_argument("name", help="the member's user name")
    member.add_argument("--role", choices=("edit", "read"), required=True,
                        help="edit: may log runs into the project's experiments; read: may only read")
    member.add_argument("--tracking-uri", help="the server (default MLFLOW_TRACKING_URI)")
    member.add_argument("--password-env", default=MEMBER_PASSWORD_ENV,
                        help=f"the environment variable holding the new member's password (default {MEMBER_PASSWORD_ENV})")
    member.set_defaults(handler=_cmd_team_user)
    auth_config = commands.add_parser("team-auth-config", help="write the basic-auth config of the shared MLflow "
                                                               "server into DIR (outside git)")
    auth_config.add_argument("directory")
    auth_config.set_defaults(handler=_cmd_team_auth_config)
    certs = commands.add_parser("cluster-certs", help="write a CA and the Dask scheduler's, workers' and client's "
                                                      "TLS certificates into DIR (outside git; docs/cluster.md)")
    certs.add_argument("directory")
    certs.add_argument("--host", action="append", help="a name or IP the scheduler and workers are reached at "
                                                       "(repeatable; default: 127.0.0.1, localhost, this machine)")
    certs.set_defaults(handler=_cmd_cluster_certs)

    ui_urls = commands.add_parser("ui-urls", help="the project's experiments in the MLflow UI's model-training view")
    ui_urls.add_argument("--base-url", default="http://127.0.0.1:5000", help="where the UI is served")
    ui_urls.add_argument("--store", help="tracking URI (default: MLFLOW_TRACKING_URI or the repository's mlflow.db)")
    ui_urls.set_defaults(handler=_cmd_ui_urls)

    runs = commands.add_parser("runs", help="the MLflow runs of one DVC experiment (a `dvc exp show` row)")
    which = runs.add_mutually_exclusive_group(required=True)
    which.add_argument("--exp", help="the experiment's name, as `dvc exp show` lists it")
    which.add_argument("--workspace", action="store_true", help="the runs of the workspace's own `dvc repro`")
    runs.add_argument("--store", help="tracking URI (default: MLFLOW_TRACKING_URI or the repository's mlflow.db)")
    runs.add_argument("--base-url", default="http://127.0.0.1:5000", help="where the MLflow UI is served")
    runs.set_defaults(handler=_cmd_runs)

    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except ElasticContextError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
