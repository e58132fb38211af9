"""Options more than one command shares: those of a planned pull under a force limit."""

from __future__ import annotations

import argparse


def add_plan_options(plan: argparse.ArgumentParser, models: str, layout: str, alpha: float | str) -> None:
    """--models (default `models`, holding `layout`), --force-limit, --seed, --alpha (default `alpha`: a
    rate, or the words saying what it is when not given) and --margin: what `real plan` and `sim plan`
    both take."""
    plan.add_argument("--models", default=models, help=f"trained models, {layout}")
    plan.add_argument("--force-limit", type=float, required=True, help="F_lim [N]")
    plan.add_argument("--seed", type=int, default=0, help="seed of the model (default 0)")
    plan.add_argument("--alpha", type=float, default=None if isinstance(alpha, str) else alpha,
                      help="target violation rate of the calibrated margin (default "
                           f"{alpha if isinstance(alpha, str) else format(alpha, 'g')})")
    plan.add_argument("--margin", type=float, help="a margin δ [N] of your own instead of the calibrated one")
