"""The fused C++ kernels of the shared-topology path: built here, exact, deterministic, safe to build."""

import os
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import torch

from elastic_context.models import fused
from elastic_context.models.gnn import ECGraphNet
from elastic_context.sim.mesh import grid_edges

EDGES = torch.as_tensor(grid_edges(4))
ROOT = Path(__file__).resolve().parents[1]


def batch(graphs: int, dtype=torch.float64):
    generator = torch.Generator().manual_seed(0)
    return (torch.randn(graphs, 16, 7, generator=generator, dtype=dtype),
            torch.randn(graphs, 3, generator=generator, dtype=dtype))


def outputs_and_gradients(model, x, context):
    model.zero_grad()
    displacement, force = model(x, EDGES, context)
    (displacement.square().mean() + force.square().mean()).backward()
    return [displacement.detach(), force.detach()] + [p.grad.clone() for p in model.parameters()]


def test_the_kernels_are_built_on_this_machine():
    # CI and developer machines have g++: the fast path must not silently fall back to eager.
    assert fused.fused_available(), "the fused kernels did not build (see the RuntimeWarning)"


def test_the_eager_fallback_gives_the_same_numbers(monkeypatch):
    assert fused.fused_available(), "no kernels: this would compare the eager path with itself"
    torch.manual_seed(0)
    model = ECGraphNet(3).double()
    x, context = batch(20)
    with_kernels = outputs_and_gradients(model, x, context)
    monkeypatch.setattr(fused, "compiled_kernel", lambda: None)
    eager = outputs_and_gradients(model, x, context)
    for a, b in zip(with_kernels, eager):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=1e-12)


def test_results_do_not_depend_on_the_thread_count():
    torch.manual_seed(0)
    model = ECGraphNet(3)
    x, context = batch(33, torch.float32)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = outputs_and_gradients(model, x, context)
        torch.set_num_threads(2)
        two = outputs_and_gradients(model, x, context)
    finally:
        torch.set_num_threads(threads)
    for a, b in zip(one, two):
        assert torch.equal(a, b)


def test_an_edge_index_outside_the_graph_is_refused():
    torch.manual_seed(0)
    block = ECGraphNet(1).blocks[0]
    h, c = torch.randn(16, 16, 4), torch.randn(16, 4)
    source, target = EDGES.clone()
    source[3] = 16  # one past the last node
    with pytest.raises(RuntimeError, match="edge 3 has a node index outside"):
        fused.message_block(h, c, block.first_i, block.first_s, block.first_c, block.message_rest[1], source, target,
                            kernel=True)


def test_a_build_that_fails_half_way_leaves_nothing_a_later_run_would_trust(tmp_path, monkeypatch):
    import torch.utils.cpp_extension

    def crashing_load(name, sources, build_directory, **_):
        (tmp_path / "kernels" / os.path.basename(build_directory) / f"{name}.so").write_bytes(b"half a library")
        raise RuntimeError("compiler killed")

    monkeypatch.setattr(torch.utils.cpp_extension, "load", crashing_load)
    library = tmp_path / "kernels" / "lib.so"
    with pytest.raises(RuntimeError, match="compiler killed"):
        fused.build_library(library)
    assert not library.exists()
    assert list((tmp_path / "kernels").iterdir()) == []  # the temporary build folder is gone too


def test_the_library_cache_key_changes_with_the_source_and_the_cpu(monkeypatch, tmp_path):
    key = fused.library_path()
    monkeypatch.setattr(fused, "cpu_identity", lambda: b"another cpu")
    assert fused.library_path() != key
    assert key.parent == fused.kernel_dir() and key.name.startswith(fused.MODULE_NAME)


def test_only_cpu_tensors_take_the_kernels_other_devices_the_eager_path():
    assert fused.uses_kernel(torch.zeros(16, 4, 2), 16) == fused.fused_available()
    assert not fused.uses_kernel(torch.zeros(16, 4, 2, device="meta"), 16)  # any non-CPU device: eager, never built
    model = ECGraphNet(1, hidden=16, steps=1).to("meta")  # shapes only: runs no kernel
    x = torch.zeros(3, 16, 7, device="meta")
    assert not model.uses_kernel(x)
    h = fused.feature_major_mlp(model.node_encoder, x.permute(2, 1, 0), kernel=False)
    block = model.blocks[0]
    _, norm, _ = block.message_rest
    source, target = torch.as_tensor(grid_edges(4)).to("meta")
    summed = fused.message_block(h, torch.zeros(16, 3, device="meta"), block.first_i, block.first_s, block.first_c,
                                 norm, source, target, kernel=False)
    assert h.shape == summed.shape == (16, 16, 3) and summed.device.type == "meta"


def test_the_width_limit_is_the_kernels_own():
    source = fused.SOURCE.read_text()
    assert f"constexpr int64_t kMaxHidden = {fused.MAX_HIDDEN};" in source


@pytest.mark.parametrize("hidden", [24, fused.MAX_HIDDEN + 32])  # not a tile's 16; beyond the kernels' tiles
def test_a_width_other_than_16_runs_through_the_path_that_serves_it(hidden, recwarn):
    assert fused.fused_available()
    torch.manual_seed(0)
    model = ECGraphNet(3, hidden=hidden, steps=2).double()
    x, context = batch(20)
    served = outputs_and_gradients(model, x, context)
    too_wide = [w for w in recwarn.list if "runs the eager path" in str(w.message)]
    assert len(too_wide) == (hidden > fused.MAX_HIDDEN)  # one warning, not one per layer
    assert fused.uses_kernel(x.permute(2, 1, 0), hidden) == (hidden <= fused.MAX_HIDDEN)
    from torch_geometric.data import Batch, Data

    graphs = [Data(x=x[g], edge_index=EDGES, edge_attr=context[g].expand(EDGES.shape[1], -1)) for g in range(20)]
    reference = Batch.from_data_list(graphs)
    model.zero_grad()
    displacement, force = model.reference(reference.x, reference.edge_index, reference.edge_attr, reference.batch)
    (displacement.square().mean() + force.square().mean()).backward()
    expected = [displacement.detach().reshape(20, 16, 3), force.detach()] + [p.grad.clone() for p in model.parameters()]
    for a, b in zip(served, expected):
        torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-10)


def test_processes_that_need_the_library_at_once_build_it_once(tmp_path, monkeypatch):
    builds = []

    def slow_build(path):
        builds.append(path)
        time.sleep(0.5)  # long enough that the other thread asks while this one builds
        path.write_bytes(b"a library")

    monkeypatch.setattr(fused, "build_library", slow_build)
    library = tmp_path / "kernels" / "lib.so"
    start = threading.Barrier(2)

    def ask():
        start.wait()
        return fused.built_library(library)

    with ThreadPoolExecutor(2) as pool:
        answers = list(pool.map(lambda _: ask(), range(2)))
    assert answers == [library, library] and builds == [library]
    assert library.read_bytes() == b"a library"


def test_the_install_builds_the_library_beside_the_bytecode_compile():
    plan = subprocess.run(["make", "-n", "-B", "install-test"], cwd=ROOT, capture_output=True, text=True, check=True)
    [line] = [line for line in plan.stdout.splitlines() if "compileall" in line]
    assert line.startswith(".venv/bin/python -c 'from elastic_context.models.fused import fused_available; "
                           "fused_available()' & ") and line.endswith("wait $kernels"), line
