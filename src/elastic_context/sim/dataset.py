"""Simulate many textiles in parallel, reusing finished episodes whose config matches.

The textiles run as tasks of `compute.executor`: local processes by default, or a Dask cluster's
workers (ELASTIC_CONTEXT_SCHEDULER). A task returns its episode and this process writes it
(atomically), so workers need no shared file system, and a worker that dies mid-textile loses
only that textile, which the scheduler reruns elsewhere.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr
from tqdm import tqdm

from elastic_context import compute
from elastic_context.config import SimulateConfig
from elastic_context.io import remove_stale_temporaries
from elastic_context.sim import storage
from elastic_context.errors import SimulationError
from elastic_context.sim.episode import simulate_textile
from elastic_context.sim.records import Episode, EpisodeConfig, SceneConfig


def _fields_from(record, cfg: SimulateConfig, **given):
    """`record` (a config dataclass) with every field not `given` read from the params of the same
    name, as the field's own type: so the config hash of an episode depends on the values only."""
    cast = {"float": float, "int": int}
    values = {f.name: cast[f.type](getattr(cfg, f.name)) for f in dataclasses.fields(record) if f.name not in given}
    return record(**values, **given)


def episode_config(cfg: SimulateConfig) -> EpisodeConfig:
    return _fields_from(EpisodeConfig, cfg, scene=_fields_from(SceneConfig, cfg), n_ec=tuple(cfg.n_ec))


def config_hash(cfg: EpisodeConfig) -> str:
    """A stable digest of everything that shapes an episode except k."""
    text = json.dumps(dataclasses.asdict(cfg), sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def simulate_one(k: float, cfg: EpisodeConfig) -> tuple[float, Episode | None, str | None, float]:
    """(k, episode, None, wall s), or (k, None, reason, wall s) when the textile failed the stability check."""
    started = time.perf_counter()
    try:
        return k, simulate_textile(k, cfg), None, time.perf_counter() - started
    except SimulationError as error:
        return k, None, str(error), time.perf_counter() - started


@dataclass
class SimulationRun:
    episodes: dict[float, Episode] = field(default_factory=dict)
    failures: dict[float, str] = field(default_factory=dict)
    reused: list[float] = field(default_factory=list)
    wall_s: dict[float, float] = field(default_factory=dict)  # the textiles simulated by this run


def simulate_all(k_values: list[float], cfg: EpisodeConfig, out_dir: Path, workers: int) -> SimulationRun:
    """Every k not already on disk with the same config hash is simulated; failures are collected
    (their k and reason), the others are kept. Files for k outside `k_values` are removed."""
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out_dir)  # left by a writer that was killed; never reused
    digest = config_hash(cfg)
    wanted = {storage.episode_path(out_dir, k).name for k in k_values}
    for stale in out_dir.glob("*.h5"):
        if stale.name not in wanted:
            stale.unlink()
    run = SimulationRun()
    todo = []
    for k in k_values:
        path = storage.episode_path(out_dir, k)
        if storage.stored_hash(path) == digest:
            run.reused.append(k)
        else:
            todo.append(k)
    if todo:
        with compute.executor(min(workers, len(todo))) as pool:
            tqdm.write(f"simulate: {len(todo)} textile(s) on {pool.where}")
            futures = [pool.submit(simulate_one, k, cfg) for k in todo]
            for future in tqdm(pool.as_completed(futures), total=len(futures), desc="simulate textiles", unit="textile"):
                k, episode, failure, wall_s = future.result()
                run.wall_s[k] = wall_s
                if failure:
                    run.failures[k] = failure
                    tqdm.write(f"simulate: FAILED {failure}")
                else:
                    storage.write_episode(storage.episode_path(out_dir, k), episode, cfg, digest)
    for k in k_values:
        if k not in run.failures:
            run.episodes[k] = storage.read_episode(storage.episode_path(out_dir, k))
    return run


def summarize(run: SimulationRun) -> dict:
    """What the physics gave (data/sim/summary.json): the same episodes give the same summary."""
    textiles = [{"k": k, "force_at_amax_n": float(e.force[-1]), "ec1_pa": float(e.ec[1][0]) if 1 in e.ec else None,
                 "steps": e.steps} for k, e in sorted(run.episodes.items())]
    ks = np.array([t["k"] for t in textiles], dtype=float)
    summary = {"textiles": textiles, "n_textiles": len(textiles),
               "failures": [{"k": k, "reason": why} for k, why in sorted(run.failures.items())]}
    if len(textiles) >= 3:
        summary["spearman_k_force_at_amax"] = float(spearmanr(ks, [t["force_at_amax_n"] for t in textiles]).statistic)
        if all(t["ec1_pa"] is not None for t in textiles):
            summary["spearman_k_ec1"] = float(spearmanr(ks, [t["ec1_pa"] for t in textiles]).statistic)
    return summary


def timings(run: SimulationRun) -> dict:
    """How this run went (data/sim/timings.json, declared variable in docs/reliability.md): the wall
    time of each textile it simulated, and the textiles it reused from an earlier run."""
    return {"simulated": [{"k": k, "wall_s": wall} for k, wall in sorted(run.wall_s.items())],
            "reused": sorted(run.reused), "wall_s_total": float(sum(run.wall_s.values()))}
