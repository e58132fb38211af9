"""The EC graph network: shapes, fast path == reference, permutation equivariance, EC reaches output."""

import pytest
import torch
from torch_geometric.data import Batch, Data

from elastic_context.models.gnn import NODE_INPUT, ECGraphNet
from elastic_context.sim.mesh import grid_edges

EDGES = torch.as_tensor(grid_edges(4))  # 16 nodes, 48 directed edges


def make_batch(graphs: int, n_ec: int, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    x = torch.randn(graphs, 16, NODE_INPUT, generator=generator)
    context = torch.randn(graphs, max(n_ec, 1), generator=generator)
    data = [Data(x=x[g], edge_index=EDGES, edge_attr=context[g].expand(EDGES.shape[1], -1)) for g in range(graphs)]
    return x, context, Batch.from_data_list(data)


def test_output_shapes():
    torch.manual_seed(0)
    model = ECGraphNet(n_ec=2)
    _, _, batch = make_batch(3, 2)
    displacement, force = model(batch.x, batch.edge_index, batch.edge_attr, batch.batch)
    assert displacement.shape == (48, 3) and force.shape == (3,)


def outputs_and_gradients(model, x, context, batch, shared: bool):
    model.zero_grad()
    if shared:
        displacement, force = model.forward_shared(x, EDGES, context)
        displacement = displacement.reshape(-1, 3)
    else:
        displacement, force = model(batch.x, batch.edge_index, batch.edge_attr, batch.batch)
    (displacement.square().mean() + force.square().mean()).backward()
    return displacement.detach(), force.detach(), [p.grad.clone() for p in model.parameters()]


@pytest.mark.parametrize("dtype, tolerance", [(torch.float32, 1e-5), (torch.float64, 1e-12)])
def test_shared_topology_path_equals_reference_outputs_and_gradients(dtype, tolerance):
    """Same weights, same numbers. In float32 the sums run in another order, so gradients are
    compared relative to each tensor's largest entry; float64 shows the algebra is exact."""
    torch.manual_seed(0)
    model = ECGraphNet(n_ec=5).to(dtype)
    x, context, batch = make_batch(4, 5)
    x, context = x.to(dtype), context.to(dtype)
    batch.x, batch.edge_attr = batch.x.to(dtype), batch.edge_attr.to(dtype)
    ref_disp, ref_force, ref_grads = outputs_and_gradients(model, x, context, batch, shared=False)
    fast_disp, fast_force, fast_grads = outputs_and_gradients(model, x, context, batch, shared=True)
    torch.testing.assert_close(fast_disp, ref_disp, atol=tolerance, rtol=tolerance)
    torch.testing.assert_close(fast_force, ref_force, atol=tolerance, rtol=tolerance)
    for fast, ref in zip(fast_grads, ref_grads):
        assert torch.isfinite(fast).all()
        assert float((fast - ref).abs().max()) <= tolerance * max(float(ref.abs().max()), 1.0)


def test_relabelling_nodes_permutes_the_outputs():
    torch.manual_seed(0)
    model = ECGraphNet(n_ec=1)
    x, context, _ = make_batch(1, 1)
    permutation = torch.randperm(16, generator=torch.Generator().manual_seed(1))
    inverse = torch.argsort(permutation)
    relabelled_edges = inverse[EDGES]  # node old → new label
    disp, force = model.forward_shared(x, EDGES, context)
    disp_p, force_p = model.forward_shared(x[:, permutation], relabelled_edges, context)
    torch.testing.assert_close(disp_p, disp[:, permutation], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(force_p, force, atol=1e-5, rtol=1e-5)


def test_the_context_reaches_the_force_prediction():
    torch.manual_seed(0)
    model = ECGraphNet(n_ec=2)
    x, context, _ = make_batch(1, 2)
    _, force = model.forward_shared(x, EDGES, context)
    _, other = model.forward_shared(x, EDGES, context + 1.0)
    assert not torch.allclose(force, other)
