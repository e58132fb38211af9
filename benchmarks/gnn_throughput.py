"""EC-GNN training throughput: the plain PyG DataLoader path vs the shared-topology fast path,
the same model, the same weights and the same batches, measured side by side in one run.

    python benchmarks/gnn_throughput.py [--graphs 2640] [--rounds 3] [--n-ec 5]

Both paths do the same training work per batch of 32 graphs (paper scale: 12×12 grid, hidden 16,
T = 8): forward, MSE of displacement and force, backward, Adam step (fused, both paths).
- reference: a list of `torch_geometric.data.Data` graphs (edge features = EC repeated on every
  edge) through `torch_geometric.loader.DataLoader`, `ECGraphNet.forward` (MessagePassing);
- fast: resident (B, V, F) tensors indexed a batch at a time (`batch_loader`) and
  `ECGraphNet.forward_shared` (W_c·c per graph, not per edge; one shared edge_index).

Before timing, one batch is run through both paths from the same weights and their losses
and gradients are compared (they must agree to 1e-5). Prints a table and, as its last line,
JSON with reference_graphs_per_s, fast_graphs_per_s and speedup.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import statistics
import time

import torch
import torch_geometric
from torch_geometric.data import Data
from torch_geometric.loader import DataLoader

from elastic_context.models.gnn import NODE_INPUT, ECGraphNet
from elastic_context.sim.mesh import grid_edges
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
        displacement, force = model(batch.x, batch.edge_index, batch.edge_attr, batch.batch)
        loss = loss_of(displacement, force, batch.displacement, batch.force)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()


def fast_epoch(model, optimizer, loader, edge_index) -> None:
    for x, context, target_displacement, target_force in loader:
        displacement, force = model.forward_shared(x, edge_index, context)
        loss = loss_of(displacement, force, target_displacement, target_force)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()


def check_same_numbers(model, edge_index, tensors) -> float:
    """Largest absolute difference between the two paths' losses and gradients on one batch."""
    x, context, displacement, force = (t[:BATCH] for t in tensors)
    data = [Data(x=x[g], edge_index=edge_index, edge_attr=context[g].expand(edge_index.shape[1], -1))
            for g in range(BATCH)]
    batch = next(iter(DataLoader(data, batch_size=BATCH)))
    differences = []
    gradients = []
    for run in ("reference", "fast"):
        model.zero_grad()
        if run == "reference":
            out_disp, out_force = model(batch.x, batch.edge_index, batch.edge_attr, batch.batch)
            out_disp = out_disp.reshape(BATCH, -1, 3)
        else:
            out_disp, out_force = model.forward_shared(x, edge_index, context)
        loss = loss_of(out_disp, out_force, displacement, force)
        loss.backward()
        differences.append(float(loss))
        gradients.append([p.grad.clone() for p in model.parameters()])
    grad_diff = max(float((a - b).abs().max()) for a, b in zip(*gradients))
    return max(abs(differences[0] - differences[1]), grad_diff)


def interleaved_graphs_per_second(epochs: dict, graphs: int, rounds: int) -> dict[str, float]:
    """Median graphs/s per path over `rounds` rounds, each round one epoch of every path in turn,
    so that a noisy neighbour on a shared machine slows both paths alike."""
    for run_epoch in epochs.values():
        run_epoch()  # warm-up: allocator, first-call dispatch
    seconds = {name: [] for name in epochs}
    for _ in range(rounds):
        for name, run_epoch in epochs.items():
            start = time.perf_counter()
            run_epoch()
            seconds[name].append(time.perf_counter() - start)
    return {name: graphs / statistics.median(values) for name, values in seconds.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graphs", type=int, default=2640, help="training graphs per epoch (paper: 2640)")
    parser.add_argument("--rounds", type=int, default=3, help="timed epochs per path (after one warm-up epoch)")
    parser.add_argument("--n-ec", type=int, default=5)
    args = parser.parse_args()

    torch.manual_seed(0)
    edge_index = torch.as_tensor(grid_edges(GRID))
    tensors = synthetic_graphs(args.graphs, args.n_ec, seed=0)
    initial = ECGraphNet(n_ec=args.n_ec, hidden=16, steps=8)
    max_difference = check_same_numbers(copy.deepcopy(initial), edge_index, tensors)
    if max_difference > 1e-5:
        raise SystemExit(f"the two paths disagree by {max_difference:.2e} (> 1e-5): not the same model")

    x, context, displacement, force = tensors
    data = [Data(x=x[g], edge_index=edge_index, edge_attr=context[g].expand(edge_index.shape[1], -1),
                 displacement=displacement[g], force=force[g:g + 1]) for g in range(args.graphs)]
    reference_loader = DataLoader(data, batch_size=BATCH, shuffle=True,
                                  generator=torch.Generator().manual_seed(0))
    reference_model = copy.deepcopy(initial)
    reference_optimizer = torch.optim.Adam(reference_model.parameters(), lr=3e-4, fused=True)
    fast_loader = batch_loader(tensors, BATCH, seed=0)
    fast_model = copy.deepcopy(initial)
    fast_optimizer = torch.optim.Adam(fast_model.parameters(), lr=3e-4, fused=True)
    speeds = interleaved_graphs_per_second({
        "reference": lambda: reference_epoch(reference_model, reference_optimizer, reference_loader),
        "fast": lambda: fast_epoch(fast_model, fast_optimizer, fast_loader, edge_index),
    }, args.graphs, args.rounds)
    reference, fast = speeds["reference"], speeds["fast"]

    result = {
        "graphs": args.graphs, "rounds": args.rounds, "batch_size": BATCH, "n_ec": args.n_ec,
        "nodes_per_graph": GRID * GRID, "directed_edges_per_graph": int(edge_index.shape[1]),
        "max_abs_difference_loss_and_gradients": max_difference,
        "reference_graphs_per_s": round(reference, 1), "fast_graphs_per_s": round(fast, 1),
        "reference_s_per_epoch": round(args.graphs / reference, 2), "fast_s_per_epoch": round(args.graphs / fast, 2),
        "speedup": round(fast / reference, 2),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__} "
                   f"({torch.get_num_threads()} threads), torch_geometric {torch_geometric.__version__}, "
                   f"Python {platform.python_version()}",
    }
    print(f"{'path':<34}{'graphs/s':>10}{'s/epoch':>10}")
    print(f"{'reference (PyG DataLoader)':<34}{reference:>10.1f}{args.graphs / reference:>10.2f}")
    print(f"{'fast (shared topology, resident)':<34}{fast:>10.1f}{args.graphs / fast:>10.2f}")
    print(f"speed-up {fast / reference:.2f}×; paths agree to {max_difference:.1e}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
