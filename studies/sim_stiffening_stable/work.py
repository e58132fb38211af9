"""The work of one task of studies/sim_stiffening_stable: the whole episode (stretch and dressing
task) of one crimped textile fitted by studies/sim_stiffening, or of today's flat cloth at one k,
under the stability guard with the step-1 settings; its outcome, cost, largest task strain and
approach. Importable by name, so that the worker processes of studies/tasks.run_tasks can run it.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from elastic_context.config import load_params
from elastic_context.errors import SimulationError
from elastic_context.sim import episode
from elastic_context.sim.dataset import episode_config
from elastic_context.sim.records import task_substeps

FITS = Path(__file__).resolve().parent.parent / "sim_stiffening" / "sim_stiffening.jsonl"


def key(row: dict) -> str:
    return f"{row['kind']}:{row['name']}"


def fitted_textiles(path: Path = FITS) -> list[dict]:
    """studies/sim_stiffening's best crimped fit of each real textile: name, k, crimp, damping and
    the real strain range (a stretch is allowed as far as the fit's was)."""
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [{"name": r["name"], "k": r["best"]["k"], "crimp": r["best"]["crimp"], "damping": r["best"]["damping"],
             "strain_range": r["strain_range"]} for r in rows if r["kind"] == "fit" and r["best"]]


def run(task: dict) -> dict:
    """One episode as the simulate stage makes it, with `max_approach_m` from the task."""
    cfg = episode_config(load_params(task["params"] or "params.yaml").simulate)
    cfg = dataclasses.replace(cfg, max_approach_m=task["max_approach_m"],
                              max_stretch_strain=max(cfg.max_stretch_strain, task["max_stretch_strain"]))
    row = {"kind": task["kind"], "name": task["name"], "k": task["k"], "crimp": task["crimp"],
           "damping": task["damping"], "substeps": task_substeps(task["k"], cfg)}
    started = time.perf_counter()
    try:
        result = episode.simulate_textile(task["k"], cfg, task["crimp"], task["damping"])
    except SimulationError as error:
        return {**row, "stable": False, "reason": str(error), "wall_s": time.perf_counter() - started}
    return {**row, "stable": True, "wall_s": time.perf_counter() - started, "steps": result.steps,
            "task_strain": result.task_strain, "approach_m": result.approach_m,
            "force_at_a_max_n": float(result.force[-1])}
