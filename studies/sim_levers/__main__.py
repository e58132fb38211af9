"""Can a simulated textile be made cheaper without changing its physics? Each lever is measured
against the current settings on the same textiles, side by side in one run.

    python -m studies.sim_levers [--k 20 70 119] [--workers 2] [--out studies/sim_levers/sim_levers.json]

For every k and every lever: the dressing task's steps and wall time, F(a_max) (the force at the
last action) and its change against the current settings; a lever that makes the textile unstable
is reported with the simulator's reason. EC_1 comes from the context stretch, which no lever here
touches. Then Bullet's own profile of one contact step (STATE_LOGGING_PROFILE_TIMINGS) says where
a step's time goes. Prints a table and, as its last line, the JSON.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import re
import tempfile
from pathlib import Path

import pybullet as pb

from elastic_context.io import write_json_atomic
from elastic_context.sim.dataset import episode_config
from elastic_context.sim.scene import ClothScene
from studies.sim_levers import work
from studies.sim_levers.work import CURRENT, LEVERS
from studies.tasks import main_guard, run_tasks

def step_profile(params: str | None, steps: int = 50) -> dict[str, float]:
    """ms per step inside Bullet's timers for a cloth draped on the sphere (k = 70)."""
    cfg = episode_config(work.simulate_config(params))
    with tempfile.TemporaryDirectory() as scratch, \
            ClothScene(70.0, cfg.scene, cfg.task_dt, with_sphere=True, cloth_height=cfg.scene.cloth_height_m) as scene:
        for _ in range(int(round(cfg.task_settle_s / cfg.task_dt))):
            scene.step()
        for _ in range(400):  # onto the sphere: the contact solve is the expensive part
            scene.targets[:, 2] -= cfg.task_speed * cfg.task_dt
            scene.step()
        log = pb.startStateLogging(pb.STATE_LOGGING_PROFILE_TIMINGS, str(Path(scratch) / "timings.json"),
                                   physicsClientId=scene.client)
        for _ in range(steps):
            scene.targets[:, 2] -= cfg.task_speed * cfg.task_dt
            scene.step()
        pb.stopStateLogging(log, physicsClientId=scene.client)
        events = json.loads(next(Path(scratch).glob("timings.json*")).read_text())["traceEvents"]
    totals, open_events = collections.Counter(), []
    for event in events:
        name = re.sub(r"\d+$", "", event["name"])  # PyBullet numbers every timer call
        if event["ph"] == "B":
            open_events.append((name, event["ts"]))
        elif event["ph"] == "E":
            for index in range(len(open_events) - 1, -1, -1):
                if open_events[index][0] == name:
                    totals[name] += event["ts"] - open_events.pop(index)[1]
                    break
    keep = ("internalSingleStepSimulation", "CRSolve", "multiply", "performDiscreteCollisionDetection")
    return {name: totals[name] / 1000 / steps for name in keep}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--k", type=float, nargs="+", default=[20.0, 70.0, 119.0])
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "sim_levers.json")
    parser.add_argument("--params", help="a params file whose simulate settings are the current ones (default: "
                                         "SimulateConfig's built-in defaults)")
    args = parser.parse_args()
    tasks = [{"k": k, "lever": lever, "params": args.params} for k in args.k for lever in LEVERS]
    rows = run_tasks(tasks, work.measure, None, args.workers, work.key, unit="textiles")  # side by side: no resume
    current = {row["k"]: row for row in rows if row["lever"] == CURRENT}
    print(f"{'k':>5}  {'lever':<58}{'steps':>7}{'s':>7}{'F(a_max) N':>12}{'change':>9}")
    for row in rows:
        if "failed" in row:
            print(f"{row['k']:>5g}  {row['lever']:<58}  FAILED: {row['failed']}")
            continue
        base = current[row["k"]]
        row["force_change"] = row["force_at_amax_n"] / base["force_at_amax_n"] - 1
        row["step_ratio"] = base["steps"] / row["steps"]
        print(f"{row['k']:>5g}  {row['lever']:<58}{row['steps']:>7}{row['wall_s']:>7.1f}"
              f"{row['force_at_amax_n']:>12.3f}{row['force_change']:>+9.1%}")
    profile = step_profile(args.params)
    step = profile["internalSingleStepSimulation"]
    print(f"one contact step: {step:.1f} ms in Bullet; the implicit solve (CRSolve) {profile['CRSolve']:.1f} ms "
          f"({profile['CRSolve'] / step:.0%}), collision detection {profile['performDiscreteCollisionDetection']:.1f} ms")
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, pybullet {pb.getAPIVersion()}",
              "rows": rows, "bullet_profile_ms_per_step": profile}
    write_json_atomic(args.out, result)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_guard("sim_levers", main))
