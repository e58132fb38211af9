"""Graph samples of the simulated textiles: splits by textile, node inputs, per-variant contexts.

Variants: `baseline` (no elastic information: a constant 1 on every edge), `oracle` (the
simulator's k), `ec<n>` (log of the n-dimensional EC, from the context stretch). Node input:
position (3) ‖ action (3, zeros on non-grasped nodes) ‖ grasped flag (1). Targets: per-node
displacement x^{t+1} − x^t [m] and the force F^{t+1} [N].
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from elastic_context.errors import DataError
from elastic_context.sim import storage

_EC_VARIANT = re.compile(r"^ec(\d+)$")


@dataclass(frozen=True)
class SimTextile:
    k: float
    positions: np.ndarray  # (T + 1, V, 3) [m]
    actions: np.ndarray  # (T, 3) [m]
    force: np.ndarray  # (T + 1,) [N]
    ec: dict[int, np.ndarray]  # n → (n,) [Pa]
    grasped: np.ndarray  # (G,) node indices carrying the action
    edges: np.ndarray  # (2, E)


def variant_n_ec(variant: str) -> int | None:
    """n_ec of an `ec<n>` variant; None for baseline/oracle; ValueError for an unknown name."""
    if variant in ("baseline", "oracle"):
        return None
    match = _EC_VARIANT.match(variant)
    if not match or int(match.group(1)) < 1:
        raise ValueError(f"unknown variant {variant!r}; allowed: baseline, oracle, ec<n> with n >= 1")
    return int(match.group(1))


def load_textiles(episode_dir: str | Path) -> list[SimTextile]:
    paths = sorted(Path(episode_dir).glob("k*.h5"), key=lambda p: float(p.stem[1:]))
    if not paths:
        raise DataError(f"{episode_dir}: no simulated episodes (run the simulate stage first)")
    textiles = []
    for path in paths:
        episode = storage.read_episode(path)
        with h5py.File(path, "r") as handle:
            grasped, edges = handle["grasped"][()], handle["edges"][()]
        textiles.append(SimTextile(episode.k, episode.positions, episode.actions, episode.force, episode.ec,
                                   grasped, edges))
    return textiles


def split_textiles(ks: list[float], seed: int, test_fraction: float, val_fraction: float):
    """(train, val, test) lists of k; test = round(test_fraction·n) ≥ 1 textiles never seen in training."""
    rng = np.random.default_rng(seed)
    order = [ks[i] for i in rng.permutation(len(ks))]
    n_test = max(1, int(round(test_fraction * len(ks))))
    n_val = max(1, int(round(val_fraction * len(ks))))
    if n_test + n_val >= len(ks):
        raise DataError(f"{len(ks)} textiles are too few for {n_test} test + {n_val} validation textiles")
    return sorted(order[n_test + n_val:]), sorted(order[n_test:n_test + n_val]), sorted(order[:n_test])


def context(textile: SimTextile, variant: str) -> np.ndarray:
    n_ec = variant_n_ec(variant)
    if variant == "baseline":
        return np.ones(1)
    if variant == "oracle":
        return np.array([textile.k])
    if n_ec not in textile.ec:
        raise DataError(f"variant {variant}: the episodes hold EC for n in {sorted(textile.ec)} only (simulate.n_ec)")
    return np.log(textile.ec[n_ec])


def node_inputs(positions: np.ndarray, action: np.ndarray, grasped: np.ndarray) -> np.ndarray:
    """(V, 7): position ‖ action on grasped nodes ‖ grasped flag."""
    inputs = np.zeros((positions.shape[0], 7))
    inputs[:, :3] = positions
    inputs[grasped, 3:6] = action
    inputs[grasped, 6] = 1.0
    return inputs


def one_step_arrays(textiles: list[SimTextile], variant: str):
    """Stacked one-step samples: inputs (S, V, 7), context (S, C), displacement (S, V, 3), force (S,)."""
    inputs, contexts, displacement, force = [], [], [], []
    for textile in textiles:
        c = context(textile, variant)
        for t in range(textile.actions.shape[0]):
            inputs.append(node_inputs(textile.positions[t], textile.actions[t], textile.grasped))
            contexts.append(c)
            displacement.append(textile.positions[t + 1] - textile.positions[t])
            force.append(textile.force[t + 1])
    return np.asarray(inputs), np.asarray(contexts), np.asarray(displacement), np.asarray(force)
