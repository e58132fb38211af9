"""The science commands on a single recording and on simulated episodes: `ec`, `sim evaluate`,
`sim plan`."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from elastic_context.cli.options import add_plan_options
from elastic_context.data.force_csv import read_force_csv
from elastic_context.errors import DataError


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


def _cmd_sim_evaluate(args: argparse.Namespace) -> int:
    """Rolls out every saved EC-GNN (variant/seed) on every episode in DIR, seen and unseen textiles apart."""
    from elastic_context.data.sim_graphs import load_textiles
    from elastic_context.evaluation.saved_models import evaluate_sim

    print(json.dumps(evaluate_sim(load_textiles(args.episodes), args.models, args.episodes), indent=2))
    return 0


def _cmd_sim_plan(args: argparse.Namespace) -> int:
    """The planned stop of one saved EC-GNN on one episode under a force limit, with its margin."""
    from elastic_context.data.sim_graphs import load_textile
    from elastic_context.evaluation.saved_models import plan_output, sim_calibration_margin
    from elastic_context.training.sim import load_model, rollout_many

    path = Path(args.models) / args.variant / f"{args.seed}.pt"
    if not path.is_file():
        raise DataError(f"{path}: no such model (--models DIR holds <variant>/<seed>.pt)")
    if not Path(args.episode).is_file():
        raise DataError(f"{args.episode}: no such episode file")
    module, _meta = load_model(path)
    textile = load_textile(args.episode)
    if not np.array_equal(module.edge_index.numpy(), textile.edges):
        raise DataError(f"{path}: trained on another mesh than {args.episode} (simulate.n_coarse)")
    margin, pulls = ((args.margin, 0) if args.margin is not None
                     else sim_calibration_margin(Path(args.calibration), args.variant, args.seed, args.force_limit,
                                                 args.alpha))
    _, forces = rollout_many(module, [textile], args.variant)
    displacement = np.cumsum(np.linalg.norm(textile.actions, axis=1))
    output = {"variant": args.variant, "seed": args.seed, "k": textile.k, "force_limit_n": args.force_limit,
              "margin_n": None if np.isinf(margin) else margin,  # None: the calibration pulls cannot certify alpha
              "alpha": None if args.margin is not None else args.alpha, "calibration_pulls": pulls,
              **plan_output(forces[0], textile.force[1:], displacement, args.force_limit, margin, "displacement_m")}
    print(json.dumps(output, indent=2))
    return 0


def add_ec_command(commands) -> None:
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


def add_commands(commands) -> None:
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
    sim_plan.add_argument("--episode", required=True, help="an episode file, k<k>.h5")
    add_plan_options(sim_plan, "data/models/sim", "<variant>/<seed>.pt", 0.1)
    sim_plan.add_argument("--variant", default="ec1", help="variant (default ec1)")
    sim_plan.add_argument("--calibration", default="reports/pull_detail.json",
                          help="the pull stage's calibration pulls (default reports/pull_detail.json)")
    sim_plan.set_defaults(handler=_cmd_sim_plan)
