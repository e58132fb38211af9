"""One task of studies/sim_to_real_paper: the context stretch (the simulate stage's stage 1, alone) of
one simulated textile of the paper profile. Importable by name, for the worker processes of
studies/tasks.run_tasks."""

from __future__ import annotations

from elastic_context.config import apply_overrides, load_raw_params, parse_params, profile_overrides
from elastic_context.sim.dataset import episode_config
from elastic_context.sim.episode import context_stretch


def key(row: dict) -> str:
    return f"k{row['k']:g}"


def paper_params(params: str):
    """`params` with the paper profile's simulate values (its 100 textiles): the only ones a stretch and
    this comparison read from the profile; training and tests keep `params`' own."""
    simulate = {key: value for key, value in profile_overrides("paper").items() if key.startswith("simulate.")}
    return parse_params(apply_overrides(load_raw_params(params), simulate))


def stretch(task: dict) -> dict:
    strain, stress, _raw, steps = context_stretch(task["k"], episode_config(paper_params(task["params"]).simulate))
    return {"k": task["k"], "strain": strain.tolist(), "stress_pa": stress.tolist(), "steps": steps}
