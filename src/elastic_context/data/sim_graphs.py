"""Graph samples of the simulated textiles: splits by textile, node inputs, per-variant contexts.

Variants: `baseline` (no elastic information: a constant 1 on every edge), `oracle` (the
simulator's parameters of the textile: k, and for a textile that stiffens also its crimp and
damping), `ec<n>` (log of the n-dimensional EC, from the context stretch). Node input:
position (3) ‖ action (3, zeros on non-grasped nodes) ‖ grasped flag (1). Targets: per-node
displacement x^{t+1} − x^t [m] and the force F^{t+1} [N].
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from elastic_context.config import variant_n_ec
from elastic_context.errors import DataError
from elastic_context.models.graph_inputs import NODE_INPUT
from elastic_context.sim import storage



@dataclass(frozen=True)
class SimTextile:
    k: float
    positions: np.ndarray  # (T + 1, V, 3) [m]
    actions: np.ndarray  # (T, 3) [m]
    force: np.ndarray  # (T + 1,) [N]
    ec: dict[int, np.ndarray]  # n → (n,) [Pa]
    grasped: np.ndarray  # (G,) node indices carrying the action
    edges: np.ndarray  # (2, E)
    oracle: tuple[float, ...] = ()  # what the oracle is given: (k,), or (k, crimp, damping) for a textile that stiffens

    def oracle_values(self) -> tuple[float, ...]:
        return self.oracle or (self.k,)


def load_textiles(episode_dir: str | Path) -> list[SimTextile]:
    paths = sorted(Path(episode_dir).glob("k*.h5"), key=lambda p: float(p.stem[1:]))
    if not paths:
        raise DataError(f"{episode_dir}: no simulated episodes (run the simulate stage first)")
    return [load_textile(path) for path in paths]


def load_textile(path: str | Path) -> SimTextile:
    """One episode file (`storage.read_episode`) with its mesh: what the GNN rolls out on."""
    episode = storage.read_episode(Path(path))
    with h5py.File(path, "r") as handle:
        grasped, edges = handle["grasped"][()], handle["edges"][()]
    oracle = (episode.k,) if episode.textile.plain else (episode.k, episode.crimp, episode.damping)
    return SimTextile(episode.k, episode.positions, episode.actions, episode.force, episode.ec, grasped, edges, oracle)


def fold_of(ks: list[float], repetition: int, folds: int) -> dict[float, int]:
    """Cross-validation folds stratified over k: the textiles sorted by k are cut into consecutive
    blocks of `folds`, and a permutation drawn for each block (from `repetition`) gives each of its
    textiles a different fold. So every fold spans the whole k range, and folds differ in size by
    at most one textile."""
    rng = np.random.default_rng([repetition, 0])
    ordered = sorted(ks)
    assignment = {}
    for start in range(0, len(ordered), folds):
        block = ordered[start:start + folds]
        for k, fold in zip(block, rng.permutation(folds)[:len(block)]):
            assignment[k] = int(fold)
    return assignment


def split_textiles(ks: list[float], seed: int, folds: int, val_textiles: int):
    """(train, val, test) lists of k for one run.

    The seed picks a repetition of `folds`-fold cross-validation and a fold in it: seed s tests
    fold s mod folds of repetition s // folds, so seeds 0 … folds−1 test every textile exactly once.
    The validation textiles are drawn from the others, stratified over k (one from each of
    `val_textiles` consecutive blocks), never the lowest or highest remaining k, so training
    always spans the range that validation covers."""
    if len(ks) < folds:
        raise DataError(f"{len(ks)} textiles are too few for {folds} cross-validation folds (train_sim.folds)")
    repetition, fold = divmod(seed, folds)
    assignment = fold_of(ks, repetition, folds)
    test = sorted(k for k in ks if assignment[k] == fold)
    rest = sorted(k for k in ks if assignment[k] != fold)
    interior = rest[1:-1]
    if val_textiles > len(interior):
        raise DataError(f"{len(ks)} textiles leave {len(rest)} outside the test fold: too few for "
                        f"{val_textiles} validation textiles and training (train_sim.val_textiles)")
    rng = np.random.default_rng([seed, 1])
    val = sorted(interior[int(rng.choice(block))] for block in np.array_split(np.arange(len(interior)), val_textiles))
    train = [k for k in rest if k not in val]
    return train, val, test


def context_width(variant: str, oracle_width: int = 1) -> int:
    """How many values `context` gives a textile of `variant`: its network's edge-input width
    (`oracle_width`: how many parameters make the dataset's textiles, `SimTextile.oracle`)."""
    n_ec = variant_n_ec(variant)
    if variant == "oracle":
        return oracle_width
    return 1 if n_ec is None else n_ec  # baseline: a constant 1


def context(textile: SimTextile, variant: str) -> np.ndarray:
    """The per-graph context the network sees: log EC (ec<n>), the textile's parameters (oracle) or
    a constant 1 (baseline)."""
    n_ec = variant_n_ec(variant)
    if variant == "baseline":
        return np.ones(1)
    if variant == "oracle":
        return np.array(textile.oracle_values())
    if n_ec not in textile.ec:
        raise DataError(f"variant {variant}: the episodes hold EC for n in {sorted(textile.ec)} only (simulate.n_ec)")
    return np.log(textile.ec[n_ec])


def node_inputs(positions: np.ndarray, action: np.ndarray, grasped: np.ndarray) -> np.ndarray:
    """(V, 7): position ‖ action on grasped nodes ‖ grasped flag."""
    inputs = np.zeros((positions.shape[0], NODE_INPUT))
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
