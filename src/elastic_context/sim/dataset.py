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

from elastic_context.cluster import compute
from elastic_context.config import SimulateConfig
from elastic_context.io import remove_stale_temporaries
from elastic_context.sim import storage
from elastic_context.errors import SimulationError
from elastic_context.sim.episode import simulate_textile
from elastic_context.sim.records import Episode, EpisodeConfig, SceneConfig, TextileSpec, task_substeps


def _fields_from(record, cfg: SimulateConfig, **given):
    """`record` (a config dataclass) with every field not `given` read from the params of the same
    name, as the field's own type: so the config hash of an episode depends on the values only."""
    cast = {"float": float, "int": int}
    values = {f.name: cast[f.type](getattr(cfg, f.name)) for f in dataclasses.fields(record) if f.name not in given}
    return record(**values, **given)


def episode_config(cfg: SimulateConfig) -> EpisodeConfig:
    return _fields_from(EpisodeConfig, cfg, scene=_fields_from(SceneConfig, cfg), n_ec=tuple(cfg.n_ec))


def halton(index: int, base: int) -> float:
    """The radical inverse of `index` in `base`: the index-th point of Halton's sequence in [0, 1)."""
    point, scale = 0.0, 1.0 / base
    while index:
        index, digit = divmod(index, base)
        point += digit * scale
        scale /= base
    return point


def textile_specs(cfg: SimulateConfig) -> list[TextileSpec]:
    """The textiles of the simulate stage, in k order. Textile i (from 0) has the grid's i-th k and,
    when the params ask for stiffening textiles, its crimp and damping from the (i + 1)-th point of
    Halton's sequence in bases 2 and 3: with k the points fill the (k, crimp, damping) box evenly,
    and the same params give the same textiles."""
    specs = []
    for index, k in enumerate(cfg.k_values()):
        crimp = cfg.crimp_max * halton(index + 1, 2)
        damping = (None if cfg.damping_min is None
                   else cfg.damping * (cfg.damping_min / cfg.damping) ** halton(index + 1, 3))
        specs.append(TextileSpec(float(k), crimp, damping))
    return specs


def config_hash(cfg: EpisodeConfig, textile: TextileSpec | None = None) -> str:
    """A stable digest of everything that shapes an episode except k. `task_stable_k` shapes one
    only through its substep count, and a textile's crimp and damping only where it has them: those
    enter the digest where the textile differs from today's (a flat cloth, one substep), so today's
    textiles keep the digest their files were written with."""
    values = dataclasses.asdict(cfg)
    del values["task_stable_k"]
    if textile is not None and (not textile.plain or task_substeps(textile.k, cfg) > 1):
        values["textile"] = {"crimp": textile.crimp, "damping": textile.damping,
                             "task_substeps": task_substeps(textile.k, cfg)}
    text = json.dumps(values, sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def simulate_one(textile: TextileSpec, cfg: EpisodeConfig) -> tuple[float, Episode | None, str | None, float]:
    """(k, episode, None, wall s), or (k, None, reason, wall s) when the textile failed the stability check."""
    started = time.perf_counter()
    try:
        episode = simulate_textile(textile.k, cfg, textile.crimp, textile.damping)
        return textile.k, episode, None, time.perf_counter() - started
    except SimulationError as error:
        return textile.k, None, str(error), time.perf_counter() - started


@dataclass
class SimulationRun:
    episodes: dict[float, Episode] = field(default_factory=dict)
    failures: dict[float, str] = field(default_factory=dict)
    reused: list[float] = field(default_factory=list)
    wall_s: dict[float, float] = field(default_factory=dict)  # the textiles simulated by this run


def simulate_all(textiles: list[TextileSpec | float], cfg: EpisodeConfig, out_dir: Path, workers: int) -> SimulationRun:
    """Every textile (a spec, or a k for today's flat cloth) not already on disk with the same
    config hash is simulated; failures are collected (their k and reason), the others are kept.
    Files for k outside `textiles` are removed."""
    specs = [t if isinstance(t, TextileSpec) else TextileSpec(float(t)) for t in textiles]
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out_dir)  # left by a writer that was killed; never reused
    digests = {spec.k: config_hash(cfg, spec) for spec in specs}
    wanted = {storage.episode_path(out_dir, spec.k).name for spec in specs}
    for stale in out_dir.glob("*.h5"):
        if stale.name not in wanted:
            stale.unlink()
    run = SimulationRun()
    todo = []
    for spec in specs:
        if storage.stored_hash(storage.episode_path(out_dir, spec.k)) == digests[spec.k]:
            run.reused.append(spec.k)
        else:
            todo.append(spec)
    if todo:
        with compute.executor(min(workers, len(todo)), imports=(__name__,)) as pool:
            tqdm.write(f"simulate: {len(todo)} textile(s) on {pool.where}")
            futures = [pool.submit(simulate_one, spec, cfg) for spec in todo]
            for future in tqdm(pool.as_completed(futures), total=len(futures), desc="simulate textiles", unit="textile"):
                k, episode, failure, wall_s = future.result()
                run.wall_s[k] = wall_s
                if failure:
                    run.failures[k] = failure
                    tqdm.write(f"simulate: FAILED {failure}")
                else:
                    storage.write_episode(storage.episode_path(out_dir, k), episode, cfg, digests[k])
    for spec in specs:
        if spec.k not in run.failures:
            run.episodes[spec.k] = storage.read_episode(storage.episode_path(out_dir, spec.k))
    return run


def summarize(run: SimulationRun) -> dict:
    """What the physics gave (data/sim/summary.json): the same episodes give the same summary."""
    textiles = [{"k": k, "force_at_amax_n": float(e.force[-1]), "ec1_pa": float(e.ec[1][0]) if 1 in e.ec else None,
                 "steps": e.steps} for k, e in sorted(run.episodes.items())]
    stiffening = {k: e for k, e in run.episodes.items() if not e.textile.plain}
    for entry in textiles:
        if entry["k"] in stiffening:  # today's flat textiles' entries stay as they were
            entry.update(stiffening_facts(stiffening[entry["k"]]))
    ks = np.array([t["k"] for t in textiles], dtype=float)
    summary = {"textiles": textiles, "n_textiles": len(textiles),
               "failures": [{"k": k, "reason": why} for k, why in sorted(run.failures.items())]}
    if stiffening:
        summary["ec_rises"] = sum(t["ec_rises"] for t in textiles if "ec_rises" in t)
        summary["past_the_crimp"] = sum(t["task_strain"] > t["crimp"] for t in textiles if "crimp" in t)
    if len(textiles) >= 3:
        summary["spearman_k_force_at_amax"] = float(spearmanr(ks, [t["force_at_amax_n"] for t in textiles]).statistic)
        if all(t["ec1_pa"] is not None for t in textiles):
            summary["spearman_k_ec1"] = float(spearmanr(ks, [t["ec1_pa"] for t in textiles]).statistic)
    return summary


def stiffening_facts(episode: Episode) -> dict:
    """A textile that stiffens, as the summary shows it: its parameters, whether its EC rises with
    stress (e_1 < e_2 < … < e_n at its largest n, as a knit's: `ec_rises`), by how much (e_n / e_1),
    and whether its dressing task strains it past its crimp."""
    n = max(episode.ec)
    contexts = np.asarray(episode.ec[n], dtype=float)
    return {"crimp": episode.crimp, "damping": episode.damping, "task_strain": episode.task_strain,
            "approach_m": episode.approach_m, "ec_rises": bool(np.all(np.diff(contexts) > 0)),
            "ec_last_over_first": float(contexts[-1] / contexts[0])}


def timings(run: SimulationRun) -> dict:
    """How this run went (data/sim/timings.json, declared variable in docs/reliability.md): the wall
    time of each textile it simulated, and the textiles it reused from an earlier run."""
    return {"simulated": [{"k": k, "wall_s": wall} for k, wall in sorted(run.wall_s.items())],
            "reused": sorted(run.reused), "wall_s_total": float(sum(run.wall_s.values()))}
