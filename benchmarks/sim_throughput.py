"""Simulation throughput: textiles per minute with 1 and 2 workers, and our overhead over bare
`stepSimulation` for the same scene, measured side by side in one run.

    python benchmarks/sim_throughput.py [--textiles 4] [--steps 300]

Prints a table and, as its last line, JSON with the measured numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import pybullet as pb

from elastic_context.config import SimulateConfig
from elastic_context.sim.dataset import episode_config, simulate_all
from elastic_context.sim.scene import ClothScene


def step_costs(steps: int) -> dict:
    """Per step on one trajectory: time inside bare `stepSimulation` vs the whole ClothScene step
    (PD control, force sensing, mesh read-back, stability checks). The same steps are timed both
    ways by wrapping pybullet.stepSimulation, so the scene is exactly the same."""
    cfg = episode_config(SimulateConfig())
    bare_step = pb.stepSimulation
    inside = [0.0]

    def timed_step(*args, **kwargs):
        started = time.perf_counter()
        result = bare_step(*args, **kwargs)
        inside[0] += time.perf_counter() - started
        return result

    with ClothScene(60.0, cfg.scene, cfg.task_dt, with_sphere=True, cloth_height=cfg.scene.cloth_height_m) as scene:
        for _ in range(100):  # drape onto the sphere first: the contact solve is the expensive part
            scene.checked_step()
        pb.stepSimulation = timed_step
        try:
            started = time.perf_counter()
            for _ in range(steps):
                scene.checked_step()
            total = time.perf_counter() - started
        finally:
            pb.stepSimulation = bare_step
    return {"bare_step_ms": inside[0] / steps * 1e3, "scene_step_ms": total / steps * 1e3,
            "overhead_ratio": total / inside[0]}


def textiles_per_minute(textiles: int, workers: int) -> float:
    cfg = episode_config(SimulateConfig())
    ks = [20.0 + 99.0 * i / max(textiles - 1, 1) for i in range(textiles)]
    with tempfile.TemporaryDirectory() as scratch:
        started = time.perf_counter()
        run = simulate_all(ks, cfg, Path(scratch), workers=workers)
        elapsed = time.perf_counter() - started
    if run.failures:
        raise SystemExit(f"benchmark textiles failed: {run.failures}")
    return 60.0 * textiles / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--textiles", type=int, default=4)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    costs = step_costs(args.steps)
    one = textiles_per_minute(args.textiles, workers=1)
    two = textiles_per_minute(args.textiles, workers=2)
    result = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
              "textiles": args.textiles, "textiles_per_min_1_worker": one, "textiles_per_min_2_workers": two,
              "speedup_2_over_1": two / one, **costs}
    print(f"bare stepSimulation {costs['bare_step_ms']:.1f} ms/step, ClothScene.step {costs['scene_step_ms']:.1f} ms/step "
          f"(overhead ×{costs['overhead_ratio']:.2f})")
    print(f"textiles/min: 1 worker {one:.2f}, 2 workers {two:.2f} (×{two / one:.2f})")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
