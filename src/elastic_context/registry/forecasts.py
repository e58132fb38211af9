"""What a logged model answers, from the input a controller can send as JSON, computed by the
project's own loaders and predictors (so a served forecast equals the project's own).

Real models (train_real): a table, one row per strain, with columns
    strain [-], width_m [m], ec_1 … ec_n [N/m]   (n = the run's n_EC; none for n_EC = 0)
Rows that share width and EC are one textile: its EC is what a context trial measured
(`elastic-context ec`). The answer has one column, force_n [N], row for row.

The EC-GNN (train_sim): one episode as named arrays,
    positions (V, 3) [m]: the mesh nodes' initial positions, in the mesh's node order;
    actions (T, 3) [m]: the grasped nodes' displacement at each step;
    grasped (G,): the indices of the grasped nodes;
    context: ec<n>: the textile's n EC values [Pa]; oracle: [k], or [k, crimp, damping] for a
             model trained on textiles that stiffen; baseline: [] (nothing).
The answer is the rollout's force at each of the T steps [N], the model fed back on its own predictions.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from elastic_context.data import real_samples as rs
from elastic_context.data import sim_graphs as sg
from elastic_context.data.real_records import Textile, Trial
from elastic_context.errors import DataError
from elastic_context.config import variant_n_ec

SIM_INPUTS = ("positions", "actions", "grasped", "context")


def ec_columns(n_ec: int) -> list[str]:
    return [f"ec_{i}" for i in range(1, n_ec + 1)]


def real_input_columns(n_ec: int) -> list[str]:
    return ["strain", "width_m", *ec_columns(n_ec)]


def real_context(ec: np.ndarray, n_ec: int) -> Trial:
    """A context trial that holds only what the forecasters read of one: its EC at n_EC."""
    empty = np.empty(0)
    return Trial(name="input", l0_m=math.nan, n_outliers=0, curve_strain=empty, curve_stress=empty,
                 ec={n_ec: np.asarray(ec, dtype=float)}, step_strain=empty, step_force=empty)


def real_forces(forecaster, table: pd.DataFrame) -> pd.DataFrame:
    """force_n at each row of `table` (module docstring), one `forecaster.predict` per textile."""
    columns = real_input_columns(forecaster.n_ec)
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise DataError(f"input: missing column(s) {', '.join(missing)}; a {forecaster.model} model at "
                        f"n_EC {forecaster.n_ec} takes {', '.join(columns)}")
    values = table[columns].to_numpy(dtype=float)
    if not np.isfinite(values).all():
        raise DataError(f"input: {', '.join(columns)} must be finite numbers")
    if forecaster.n_ec and (values[:, 2:] <= 0).any():
        raise DataError(f"input: {', '.join(ec_columns(forecaster.n_ec))} must be positive [N/m]")
    force = np.empty(len(table))
    textiles, which = np.unique(values[:, 1:], axis=0, return_inverse=True)
    for index, row in enumerate(textiles):
        rows = np.flatnonzero(which.reshape(-1) == index)
        textile = Textile(sample_id="input", yarn="", stitch="", direction="", width_m=float(row[0]), trials=())
        force[rows] = forecaster.predict(textile, real_context(row[1:], forecaster.n_ec), values[rows, 0])
    return pd.DataFrame({"force_n": force})


def real_example(textile: Textile, n_ec: int, points: int = 5) -> pd.DataFrame:
    """An input: `points` strains along the textile's first target trial, with the EC of its context
    trial, as the run's own evaluation pairs them (`real_samples.test_pairs`)."""
    context, targets, _ = rs.test_pairs(textile)
    strain = np.linspace(0.0, float(targets[0].step_strain.max()), points)
    table = {"strain": strain, "width_m": np.full(points, textile.width_m)}
    for name, value in zip(ec_columns(n_ec), context.ec[n_ec] if n_ec else []):
        table[name] = np.full(points, float(value))
    return pd.DataFrame(table)


def sim_episode(inputs: dict, variant: str, nodes: int, width: int) -> sg.SimTextile:
    """The episode of a request (module docstring) as the rollout reads one, checked against the
    model's mesh (`nodes` vertices) and context width (`width`: what its network's edges take)."""
    missing = [name for name in SIM_INPUTS if name not in inputs]
    if missing:
        raise DataError(f"input: missing {', '.join(missing)}; the EC-GNN takes {', '.join(SIM_INPUTS)}")
    positions = np.asarray(inputs["positions"], dtype=float).reshape(-1, 3) if np.size(inputs["positions"]) else None
    actions = np.asarray(inputs["actions"], dtype=float).reshape(-1, 3) if np.size(inputs["actions"]) else None
    if positions is None or positions.shape[0] != nodes:
        raise DataError(f"input: positions must be ({nodes}, 3), the mesh's nodes; got {np.shape(inputs['positions'])}")
    if actions is None:
        raise DataError("input: actions must be (T, 3) with T ≥ 1")
    grasped = np.asarray(inputs["grasped"], dtype=np.int64).reshape(-1)
    if grasped.size == 0 or grasped.min() < 0 or grasped.max() >= nodes:
        raise DataError(f"input: grasped must name node indices in 0 … {nodes - 1}")
    context = np.asarray(inputs["context"], dtype=float).reshape(-1)
    width = 0 if variant == "baseline" else width
    given = "k" if width == 1 else "k, crimp and damping"
    if context.size != width:
        raise DataError(f"input: context must hold {width} value(s) for variant {variant} "
                        f"({'nothing' if width == 0 else given if variant == 'oracle' else 'its EC [Pa]'}); got {context.size}")
    n_ec = variant_n_ec(variant)
    ec = {n_ec: context} if n_ec else {}
    oracle = tuple(float(value) for value in context) if variant == "oracle" else ()
    k = oracle[0] if oracle else math.nan
    return sg.SimTextile(k, positions[None], actions, np.empty(0), ec, grasped, np.empty((2, 0), dtype=np.int64), oracle)


def sim_forces(module, variant: str, inputs: dict) -> np.ndarray:
    """The rollout's force at each step [N] of one episode (module docstring)."""
    from elastic_context.training.sim import rollout

    nodes = int(module.edge_index.max()) + 1
    return rollout(module, sim_episode(inputs, variant, nodes, module.network.context_width), variant)[1]


def sim_example(textile: sg.SimTextile, variant: str) -> dict:
    """An input: a simulated textile's own first state, actions and context."""
    n_ec = variant_n_ec(variant)
    context = [] if variant == "baseline" else list(textile.oracle_values()) if variant == "oracle" else list(textile.ec[n_ec])
    return {"positions": np.asarray(textile.positions[0], dtype=float), "actions": np.asarray(textile.actions, dtype=float),
            "grasped": np.asarray(textile.grasped, dtype=np.int64), "context": np.asarray(context, dtype=float)}
