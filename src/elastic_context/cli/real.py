"""The science commands on a user's real recordings: `real inspect`, `real evaluate`, `real plan`.
`evaluate` and `plan` print a table by default and their whole result with `--json`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from elastic_context.cli.options import add_plan_options
from elastic_context.cli.tables import evaluate_table, plan_table
from elastic_context.errors import ConfigError, DataError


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


def _recordings(args: argparse.Namespace):
    """(the cleaned recordings of args.dir, the settings line)."""
    from elastic_context.data import real

    cfg, settings = _real_config(args)
    return real.load_directory(Path(args.dir), cfg), cfg, settings


def _warn(warnings: list[str]) -> None:
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr)


def _cmd_inspect(args: argparse.Namespace) -> int:
    from elastic_context.data import real
    from elastic_context.evaluation import saved_models

    result, cfg, settings = _recordings(args)
    summary = real.json_ready(real.summarize(result))
    ranges = saved_models.relative_strain_ranges(result.textiles, cfg.sigma_max)
    beyond = saved_models.beyond_fractions(result.textiles, args.models) if args.models else {}
    for textile in summary["textiles"]:
        textile["relative_strain_range"] = ranges[textile["sample_id"]]
        if args.models:
            textile["beyond_training_range"] = beyond[textile["sample_id"]]
    print(json.dumps(summary, indent=2))
    print(settings, file=sys.stderr)
    _warn(saved_models.mostly_beyond(beyond, ranges))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    """Scores every saved real-world model on DIR, each split's models apart (split → model → n_EC),
    seen and unseen textiles apart, with the share of each textile's frames beyond the models'
    training range."""
    from elastic_context.evaluation.saved_models import evaluate_real

    args.dir = args.data_dir
    result, cfg, settings = _recordings(args)
    output, warnings = evaluate_real(result.textiles, args.models, cfg.sigma_max)
    print(json.dumps(output, indent=2) if args.json else evaluate_table(output))
    print(settings, file=sys.stderr)
    _warn(warnings)
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    """The planned stop strain of one saved real-world model on every recording in DIR (its context trial
    forecasting each other trial) under a force limit, with the margin calibrated on the model's own
    calibration pulls (or --margin) and the range guard (unless --no-range-guard)."""
    from elastic_context.evaluation.saved_models import plan_real, real_margin
    from elastic_context.training.real import load_model

    if args.alpha is not None and not 0 < args.alpha < 1:
        raise ConfigError(f"--alpha: {args.alpha!r} is not allowed; allowed: a rate strictly between 0 and 1")
    path = Path(args.models) / args.split / args.model / str(args.n_ec) / f"{args.seed}.pt"
    if not path.is_file():
        raise DataError(f"{path}: no such model (--models DIR holds <split>/<model>/<n_ec>/<seed>.pt)")
    forecaster, payload = load_model(path)
    margin, source = real_margin(payload, path, args.force_limit, args.alpha, args.margin, args.calibration)
    args.dir = args.data_dir
    result, _cfg, settings = _recordings(args)
    plans = plan_real(forecaster, result.textiles, args.force_limit, margin, not args.no_range_guard)
    guard = ("off" if args.no_range_guard
             else f"on: no plan goes past u = {forecaster.train_range[1]:.3f}, the largest u the model trained on")
    output = {"model": args.model, "n_ec": args.n_ec, "seed": args.seed, "split": args.split,
              "force_limit_n": args.force_limit, "margin_n": None if np.isinf(margin) else margin, **source,
              "range_guard": guard, "plans": plans}
    print(json.dumps(output, indent=2) if args.json else plan_table(output))
    margin_text = ("∞ (the calibration pulls cannot certify α: the plans never pull)" if np.isinf(margin)
                   else f"{margin:.3f} N")
    promise = "" if source["alpha"] is None else f" at α = {source['alpha']:.3g} {source['guarantee']}"
    print(f"real plan: margin δ = {margin_text}{promise}, from {source['margin_from']}; range guard {guard}",
          file=sys.stderr)
    print(settings, file=sys.stderr)
    return 0


def _add_plan(real_commands) -> argparse.ArgumentParser:
    plan = real_commands.add_parser(
        "plan", help="how far to stretch each recording in DIR so that one trained model's forecast force stays under "
                     "a limit (its context trial forecasting each other trial), judged by the recorded force")
    add_plan_options(plan, "data/models/real", "<split>/<model>/<n_ec>/<seed>.pt",
                     "0.05 by pull; by textile, the smallest level the model's calibration textiles promise")
    plan.add_argument("--calibration", choices=("textile", "pull"), default="textile",
                      help="textile (default): the margin promises that a new textile's plans exceed the limit with "
                           "probability at most α, one score a calibration textile; pull: a promise over plans, the "
                           "calibration pulls ranked as if independent (docs/pulling.md)")
    plan.add_argument("--data-dir", required=True, help="directory of *.h5 recordings")
    plan.add_argument("--model", default="ec_curve", help="model (default ec_curve)")
    plan.add_argument("--n-ec", type=int, default=5, help="n_EC of the model (default 5)")
    plan.add_argument("--split", default="stitch", help="split family of the model (default stitch)")
    plan.add_argument("--no-range-guard", action="store_true",
                      help="let plans go past the largest u the model trained on (default: they stop there)")
    plan.set_defaults(handler=_cmd_plan)
    return plan


def add_commands(commands) -> None:
    real_parser = commands.add_parser("real", help="real textile recordings (stitch-by-stitch HDF5 format)")
    real_commands = real_parser.add_subparsers(dest="real_command", required=True)
    inspect = real_commands.add_parser("inspect", help="JSON summary of every recording in DIR")
    inspect.add_argument("dir", help="directory of *.h5 recordings")
    inspect.add_argument("--models", help="trained models (<split>/<model>/<n_ec>/<seed>.pt): also report the share "
                                          "of each textile's frames beyond their training range")
    inspect.set_defaults(handler=_cmd_inspect)
    evaluate = real_commands.add_parser(
        "evaluate", help="evaluate the trained force models (every split, model, n_ec and seed; each split apart) on DIR; "
                         "textiles a model was trained on are marked seen and aggregated apart from the unseen ones")
    evaluate.add_argument("--data-dir", required=True, help="directory of *.h5 recordings")
    evaluate.add_argument("--models", default="data/models/real", help="trained models, <split>/<model>/<n_ec>/<seed>.pt")
    evaluate.set_defaults(handler=_cmd_evaluate)
    plan = _add_plan(real_commands)
    for sub in (evaluate, plan):
        sub.add_argument("--json", action="store_true", help="print the whole result as JSON instead of a table")
    for sub in (inspect, evaluate, plan):
        sub.add_argument("--params", help="params file whose `real:` settings clean the recordings, as the pipeline "
                                          "does (default: params.yaml where it exists, else the built-in defaults)")
        sub.add_argument("--sigma-max", type=float, help="σ_max [N/m] (default: real.sigma_max of the params)")
        sub.add_argument("--keep-conditioning", action="store_true",
                         help="keep video1 (default: real.exclude_conditioning of the params, which excludes it)")
