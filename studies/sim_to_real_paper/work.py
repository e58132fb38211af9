"""One task of studies/sim_to_real_paper: the context stretch (the simulate stage's stage 1, alone) of
one simulated textile of the paper profile. Importable by name, for the spawned workers of
studies/tasks.run_tasks."""

from __future__ import annotations

from elastic_context.config import profile_params
from elastic_context.sim.dataset import episode_config
from elastic_context.sim.episode import context_stretch


def key(row: dict) -> str:
    return f"k{row['k']:g}"


def paper_params(params: str):
    return profile_params("paper", params)[1]


def stretch(task: dict) -> dict:
    strain, stress, _raw, steps = context_stretch(task["k"], episode_config(paper_params(task["params"]).simulate))
    return {"k": task["k"], "strain": strain.tolist(), "stress_pa": stress.tolist(), "steps": steps}
