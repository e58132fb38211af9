"""Stage simulate: PyBullet textiles → data/sim/{episodes/k<k>.h5, summary.json, timings.json, stress_strain.png}.

Exits non-zero (after keeping every good episode) when any textile failed the stability check.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# first: in a stage's own process it holds the cyclic collector until the imports below are done (stages/entry.py)
from elastic_context.stages.entry import add_path_options, stage_main

from elastic_context.config import load_params
from elastic_context.errors import SimulationError
from elastic_context.io import write_json_atomic
from elastic_context.plots.sim import plot_stress_strain
from elastic_context.sim.dataset import episode_config, simulate_all, summarize, textile_specs, timings


def run(params_path: Path, out_dir: Path) -> tuple[dict, dict]:
    cfg = load_params(params_path).simulate
    episode_cfg = episode_config(cfg)
    result = simulate_all(textile_specs(cfg), episode_cfg, out_dir / "episodes", cfg.workers)
    summary, timing = summarize(result), timings(result)
    write_json_atomic(out_dir / "summary.json", summary)
    write_json_atomic(out_dir / "timings.json", timing)
    if result.episodes:
        plot_stress_strain(out_dir / "stress_strain.png", result.episodes, cfg.sigma_max_pa, cfg.a_max_m)
    return summary, timing


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_path_options(parser, params="params.yaml", out="data/sim")

    return stage_main("simulate", parser, argv, lambda args: summary_line(*run(args.params, args.out)))


def summary_line(summary: dict, timing: dict) -> str:
    """The stage's one line; a SimulationError naming every failed textile (the good episodes are kept)."""
    if summary["failures"]:
        raise SimulationError("; ".join(failure["reason"] for failure in summary["failures"]))
    rho_force = summary.get("spearman_k_force_at_amax", float("nan"))
    rho_ec = summary.get("spearman_k_ec1", float("nan"))
    return f"simulate: {summary['n_textiles']} textiles ({len(timing['reused'])} reused), " \
           f"Spearman ρ(k, F(a_max)) = {rho_force:.3f}, ρ(k, EC_1) = {rho_ec:.3f}"


if __name__ == "__main__":
    sys.exit(main())
