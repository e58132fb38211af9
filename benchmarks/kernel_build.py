"""The fused kernels' build: their source as committed against the same source including torch/extension.h.

    python benchmarks/kernel_build.py [--rounds 2] [--out benchmarks/records/kernel_build.json]

models/csrc/fused.cpp includes torch/types.h (torch::Tensor and its factories) and torch/python.h
(the bindings); torch/extension.h, which it included before, adds torch's whole C++ frontend (nn,
optim, data), which nothing in it uses. Each round builds both ways, alternating, with the flags
models/fused.py builds with, each in a folder of its own (so neither reuses the other's objects);
the CPU is the compiler's (the children's user and system time). The claim is the ratio of the
medians, extension.h / committed. Then both libraries run the same EC-GNN forward and backward
through the kernels, and every output and gradient must be equal bit for bit, or the run fails.
Prints a table and, as its last line, JSON.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.cpp_extension import load

from elastic_context.io import write_json_atomic
from elastic_context.models import fused
from elastic_context.models.gnn import ECGraphNet
from elastic_context.models.graph_inputs import NODE_INPUT
from elastic_context.sim.mesh import grid_edges
from elastic_context.tracking import machine

COMMITTED_INCLUDES = "#include <torch/types.h>\n#include <torch/python.h>\n"
WHOLE_FRONTEND = "#include <torch/extension.h>\n"


def sources(scratch: Path) -> dict[str, Path]:
    committed = fused.SOURCE.read_text()
    if COMMITTED_INCLUDES not in committed:
        sys.exit(f"kernel_build.py: {fused.SOURCE} no longer includes {COMMITTED_INCLUDES!r}")
    ways = {"committed": committed, "extension_h": committed.replace(COMMITTED_INCLUDES, WHOLE_FRONTEND)}
    paths = {}
    for way, text in ways.items():
        paths[way] = scratch / f"fused_{way}.cpp"
        paths[way].write_text(text)
    return paths


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def build(source: Path, name: str, folder: Path):
    folder.mkdir()
    cpu, started = children_cpu_s(), time.perf_counter()
    module = load(name, [str(source)], extra_cflags=fused.CFLAGS, extra_ldflags=["-fopenmp"],
                  build_directory=str(folder), verbose=False)
    return time.perf_counter() - started, children_cpu_s() - cpu, module


def outputs_and_gradients(module) -> list[torch.Tensor]:
    """One forward and backward of a 5-EC network on 8 graphs of 16 nodes, through `module`'s kernels."""
    fused.compiled_kernel = lambda: module  # the functions in models/fused.py look the library up here
    torch.manual_seed(0)
    model = ECGraphNet(5)
    generator = torch.Generator().manual_seed(0)
    x = torch.randn(8, 16, NODE_INPUT, generator=generator)
    context = torch.randn(8, 5, generator=generator)
    if not model.uses_kernel(x):
        sys.exit("kernel_build.py: the network would not run through the kernels")
    displacement, force = model(x, torch.as_tensor(grid_edges(4)), context)
    (displacement.square().mean() + force.square().mean()).backward()
    return [displacement.detach(), force.detach()] + [p.grad for p in model.parameters()]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    os.environ["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])  # ninja
    rounds: dict[str, list[tuple[float, float]]] = {"committed": [], "extension_h": []}
    with tempfile.TemporaryDirectory(prefix="kernel-build-") as scratch:
        paths = sources(Path(scratch))
        modules = {}
        for index in range(args.rounds):
            order = ("committed", "extension_h") if index % 2 == 0 else ("extension_h", "committed")
            for way in order:
                wall, cpu, modules[way] = build(paths[way], f"kernel_build_{way}_{index}",
                                                Path(scratch) / f"build-{way}-{index}")
                rounds[way].append((wall, cpu))
                print(f"round {index + 1}/{args.rounds} {way:>11}: {wall:6.1f} s wall, {cpu:6.1f} s CPU", flush=True)
        answers = {way: outputs_and_gradients(module) for way, module in modules.items()}
    identical = all(torch.equal(a, b) for a, b in zip(answers["committed"], answers["extension_h"]))
    if not identical:
        sys.exit("kernel_build.py: the two libraries' outputs or gradients differ")
    medians = {way: {"wall_s": statistics.median(w for w, _ in values), "cpu_s": statistics.median(c for _, c in values)}
               for way, values in rounds.items()}
    result = {"machine": machine.cpu_description(), "cores": os.cpu_count(), "date": time.strftime("%Y-%m-%d"),
              "flags": fused.CFLAGS, "rounds": rounds, "medians": medians,
              "tensors_compared": len(answers["committed"]), "bit_identical": identical,
              "extension_h_over_committed_cpu": medians["extension_h"]["cpu_s"] / medians["committed"]["cpu_s"]}
    print(f"median CPU: extension.h {medians['extension_h']['cpu_s']:.1f} s, committed {medians['committed']['cpu_s']:.1f} s: "
          f"{result['extension_h_over_committed_cpu']:.2f}x; {len(answers['committed'])} outputs and gradients "
          "equal bit for bit")
    if args.out:
        write_json_atomic(args.out, result)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
