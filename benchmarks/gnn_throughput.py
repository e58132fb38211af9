"""EC-GNN training throughput: the plain PyG DataLoader path vs the shared-topology fast path,
the same model, the same weights and the same batches, measured side by side in one run.

    python benchmarks/gnn_throughput.py [--graphs 2640] [--rounds 3] [--n-ec 5]

Both paths do the same training work per batch of 32 graphs (paper scale: 12×12 grid, hidden 16,
T = 8): forward, MSE of displacement and force, backward, Adam step (fused, both paths; the fast
path runs it once over one buffer holding all parameters, the same arithmetic per element).
- reference: a list of `torch_geometric.data.Data` graphs (edge features = EC repeated on every
  edge) through `torch_geometric.loader.DataLoader`, `ECGraphNet.reference` (MessagePassing);
- fast: resident (B, V, F) tensors indexed a batch at a time (`batch_loader`) and
  `ECGraphNet.forward` (feature-major tensors, fused C++ kernels for the per-edge part of
  Ψ and for ReLU → LayerNorm, W_c·c per graph, one shared edge_index).

Before timing, one batch is run through both paths from the same weights and their outputs and
gradients are compared: in float64 they must agree to 1e-10 (the same algebra; measured ~1e-14);
in float32 both are also compared with the float64 result, because float32 rounding alone moves
some gradients by more than 1e-5 on some batches (ReLU → LayerNorm rows with near-zero variance
amplify it), for the reference path too. Prints a table and, as its last line, JSON with
reference_graphs_per_s, fast_graphs_per_s and speedup.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch
import torch_geometric
from torch_geometric.data import Data
from torch_geometric.loader import DataLoader

from elastic_context.io import write_text_atomic
from elastic_context.models.fused import fused_available
from elastic_context.models.gnn import NODE_INPUT, ECGraphNet
from elastic_context.sim.mesh import grid_edges
from elastic_context.training.flat_parameters import FlatAdam
from elastic_context.training.batches import batch_loader

GRID = 12
BATCH = 32


def synthetic_graphs(graphs: int, n_ec: int, seed: int):
    generator = torch.Generator().manual_seed(seed)
    vertices = GRID * GRID
    x = torch.randn(graphs, vertices, NODE_INPUT, generator=generator)
    context = torch.randn(graphs, max(n_ec, 1), generator=generator)
    displacement = torch.randn(graphs, vertices, 3, generator=generator)
    force = torch.randn(graphs, generator=generator)
    return x, context, displacement, force


def loss_of(displacement, force, target_displacement, target_force):
    return torch.mean((displacement - target_displacement) ** 2) + torch.mean((force - target_force) ** 2)


def reference_epoch(model, optimizer, loader) -> None:
    for batch in loader:
        displacement, force = model.reference(batch.x, batch.edge_index, batch.edge_attr, batch.batch)
        loss = loss_of(displacement, force, batch.displacement, batch.force)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()


def fast_epoch(model, optimizer, loader, edge_index) -> None:
    for x, context, target_displacement, target_force in loader:
        displacement, force = model(x, edge_index, context)
        loss = loss_of(displacement, force, target_displacement, target_force)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()


def outputs_and_gradients(model, edge_index, tensors, path: str, dtype: torch.dtype) -> list[torch.Tensor]:
    """One batch through one path: [displacement, force, every parameter's gradient], as float64."""
    model = copy.deepcopy(model).to(dtype)
    x, context, displacement, force = (t[:BATCH].to(dtype) for t in tensors)
    if path == "reference":
        data = [Data(x=x[g], edge_index=edge_index, edge_attr=context[g].expand(edge_index.shape[1], -1))
                for g in range(BATCH)]
        batch = next(iter(DataLoader(data, batch_size=BATCH)))
        out_disp, out_force = model.reference(batch.x, batch.edge_index, batch.edge_attr, batch.batch)
        out_disp = out_disp.reshape(BATCH, -1, 3)
    else:
        out_disp, out_force = model(x, edge_index, context)
    loss_of(out_disp, out_force, displacement, force).backward()
    return [out_disp.detach().double(), out_force.detach().double()] + [p.grad.double() for p in model.parameters()]


def max_difference(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    return max(float((x - y).abs().max()) for x, y in zip(a, b))


def check_same_numbers(model, edge_index, tensors) -> dict[str, float]:
    """Largest absolute differences of outputs and gradients on one batch, from the same weights.

    In float64 the two paths must agree to rounding (the algebra is the same): that is the gate.
    In float32 both paths are compared with the float64 reference, so that the fast path's error
    can be read against the float32 reference's own."""
    truth = outputs_and_gradients(model, edge_index, tensors, "reference", torch.float64)
    fast64 = outputs_and_gradients(model, edge_index, tensors, "fast", torch.float64)
    reference32 = outputs_and_gradients(model, edge_index, tensors, "reference", torch.float32)
    fast32 = outputs_and_gradients(model, edge_index, tensors, "fast", torch.float32)
    return {"float64_fast_vs_reference": max_difference(fast64, truth),
            "float32_fast_vs_reference": max_difference(fast32, reference32),
            "float32_reference_vs_float64": max_difference(reference32, truth),
            "float32_fast_vs_float64": max_difference(fast32, truth)}


def interleaved_epoch_seconds(epochs: dict, rounds: int) -> dict[str, list[float]]:
    """Seconds per epoch of each path over `rounds` rounds, each round one epoch of every path in
    turn, so that a noisy neighbour on a shared machine slows both paths alike."""
    for run_epoch in epochs.values():
        run_epoch()  # warm-up: allocator, first-call dispatch, kernel build
    seconds = {name: [] for name in epochs}
    for _ in range(rounds):
        for name, run_epoch in epochs.items():
            start = time.perf_counter()
            run_epoch()
            seconds[name].append(time.perf_counter() - start)
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graphs", type=int, default=2640, help="training graphs per epoch (paper: 2640)")
    parser.add_argument("--rounds", type=int, default=3, help="timed epochs per path (after one warm-up epoch)")
    parser.add_argument("--n-ec", type=int, default=5)
    parser.add_argument("--out", type=Path, help="also write the JSON result here (atomically)")
    args = parser.parse_args()

    torch.manual_seed(0)
    edge_index = torch.as_tensor(grid_edges(GRID))
    tensors = synthetic_graphs(args.graphs, args.n_ec, seed=0)
    initial = ECGraphNet(max(args.n_ec, 1), hidden=16, steps=8)
    differences = check_same_numbers(initial, edge_index, tensors)
    if differences["float64_fast_vs_reference"] > 1e-10:
        raise SystemExit(f"in float64 the two paths disagree by {differences['float64_fast_vs_reference']:.2e} "
                         "(> 1e-10): not the same model")

    x, context, displacement, force = tensors
    data = [Data(x=x[g], edge_index=edge_index, edge_attr=context[g].expand(edge_index.shape[1], -1),
                 displacement=displacement[g], force=force[g:g + 1]) for g in range(args.graphs)]
    reference_loader = DataLoader(data, batch_size=BATCH, shuffle=True,
                                  generator=torch.Generator().manual_seed(0))
    reference_model = copy.deepcopy(initial)
    reference_optimizer = torch.optim.Adam(reference_model.parameters(), lr=3e-4, fused=True)
    fast_loader = batch_loader(tensors, BATCH, seed=0)
    fast_model = copy.deepcopy(initial)
    fast_optimizer = FlatAdam(fast_model.parameters(), lr=3e-4)
    seconds = interleaved_epoch_seconds({
        "reference": lambda: reference_epoch(reference_model, reference_optimizer, reference_loader),
        "fast": lambda: fast_epoch(fast_model, fast_optimizer, fast_loader, edge_index),
    }, args.rounds)
    reference = args.graphs / statistics.median(seconds["reference"])
    fast = args.graphs / statistics.median(seconds["fast"])
    # The speed-up of each round (its two epochs ran back to back), then the median over rounds:
    # robust to the machine's speed drifting between rounds.
    paired = statistics.median(r / f for r, f in zip(seconds["reference"], seconds["fast"]))

    result = {
        "graphs": args.graphs, "rounds": args.rounds, "batch_size": BATCH, "n_ec": args.n_ec,
        "nodes_per_graph": GRID * GRID, "directed_edges_per_graph": int(edge_index.shape[1]),
        "max_abs_difference_outputs_and_gradients": {k: float(f"{v:.3g}") for k, v in differences.items()},
        "fused_kernels": fused_available(),
        "reference_graphs_per_s": round(reference, 1), "fast_graphs_per_s": round(fast, 1),
        "reference_s_per_epoch": round(args.graphs / reference, 2), "fast_s_per_epoch": round(args.graphs / fast, 2),
        "speedup": round(paired, 2),
        "speedup_of_medians": round(fast / reference, 2),
        "round_speedups": [round(r / f, 2) for r, f in zip(seconds["reference"], seconds["fast"])],
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__} "
                   f"({torch.get_num_threads()} threads), torch_geometric {torch_geometric.__version__}, "
                   f"Python {platform.python_version()}",
    }
    print(f"{'path':<34}{'graphs/s':>10}{'s/epoch':>10}")
    print(f"{'reference (PyG DataLoader)':<34}{reference:>10.1f}{args.graphs / reference:>10.2f}")
    print(f"{'fast (shared topology, resident)':<34}{fast:>10.1f}{args.graphs / fast:>10.2f}")
    print(f"speed-up {paired:.2f}× (median over rounds; of the median epochs: {fast / reference:.2f}×); "
          f"fused kernels: {fused_available()}")
    print("max |difference| of outputs and gradients on one batch, same weights: "
          + ", ".join(f"{k} {v:.1e}" for k, v in differences.items()))
    if args.out is not None:
        write_text_atomic(args.out, json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
