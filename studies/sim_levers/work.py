"""The sim_levers study's work, importable by the processes that run it (studies/tasks.py)."""

from __future__ import annotations

import dataclasses
import json
import time

from elastic_context.config import SimulateConfig
from elastic_context.errors import SimulationError
from elastic_context.sim.dataset import episode_config
from elastic_context.sim.episode import dressing_task

CURRENT = "current"
LEVERS = {  # name → EpisodeConfig changes
    CURRENT: {},
    "task_speed 0.2 m/s (2x fewer approach and action steps)": {"task_speed": 0.2},
    "task_speed 0.3 m/s (3x fewer)": {"task_speed": 0.3},
    "task_dt 1/480 s (2x fewer steps)": {"task_dt": 1.0 / 480.0},
    "task settle 0.1 s instead of 0.25 s": {"task_settle_s": 0.1},
}


def simulate_config(params: str | None) -> SimulateConfig:
    """The simulate settings levers are measured against: the built-in defaults, or a params file's."""
    if params is None:
        return SimulateConfig()
    from elastic_context.config import load_params

    return load_params(params).simulate


def measure(task: dict) -> dict:
    k, lever = task["k"], task["lever"]
    cfg = dataclasses.replace(episode_config(simulate_config(task["params"])), **LEVERS[lever])
    started = time.perf_counter()
    try:
        dressed = dressing_task(k, cfg)
        force, steps = dressed.force, dressed.steps
    except SimulationError as error:
        return {"k": k, "lever": lever, "failed": str(error)}
    return {"k": k, "lever": lever, "steps": steps, "wall_s": time.perf_counter() - started, "force_at_amax_n": float(force[-1])}


def key(row: dict) -> str:
    return json.dumps([row["k"], row["lever"]])
