"""The EC graph network: shapes, fast path == reference, permutation equivariance, EC reaches output."""

import copy

import pytest
import torch
from torch_geometric.data import Batch, Data

from elastic_context.models.gnn import ECGraphNet
from elastic_context.models.graph_inputs import NODE_INPUT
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
    model = ECGraphNet(2)
    _, _, batch = make_batch(3, 2)
    displacement, force = model.reference(batch.x, batch.edge_index, batch.edge_attr, batch.batch)
    assert displacement.shape == (48, 3) and force.shape == (3,)


def outputs_and_gradients(model, x, context, batch, shared: bool):
    model.zero_grad()
    if shared:
        displacement, force = model(x, EDGES, context)
        displacement = displacement.reshape(-1, 3)
    else:
        displacement, force = model.reference(batch.x, batch.edge_index, batch.edge_attr, batch.batch)
    (displacement.square().mean() + force.square().mean()).backward()
    return displacement.detach(), force.detach(), [p.grad.clone() for p in model.parameters()]


def in_dtype(model, x, context, batch, dtype):
    batch = batch.clone()
    batch.x, batch.edge_attr = batch.x.to(dtype), batch.edge_attr.to(dtype)
    return model.to(dtype), x.to(dtype), context.to(dtype), batch


def assert_same(fast, ref, tolerance):
    fast_disp, fast_force, fast_grads = fast
    ref_disp, ref_force, ref_grads = ref
    torch.testing.assert_close(fast_disp, ref_disp, atol=tolerance, rtol=tolerance)
    torch.testing.assert_close(fast_force, ref_force, atol=tolerance, rtol=tolerance)
    for fast_grad, ref_grad in zip(fast_grads, ref_grads):
        assert torch.isfinite(fast_grad).all()
        assert float((fast_grad - ref_grad).abs().max()) <= tolerance * max(float(ref_grad.abs().max()), 1.0)


@pytest.mark.parametrize("graphs", [4, 20, 33])  # the fused kernels' tiles: partial, full + partial, 2 full + 1
def test_shared_topology_path_equals_reference_in_float64(graphs):
    """Same weights, same numbers: in float64 the two paths agree to rounding (the algebra is exact)."""
    torch.manual_seed(0)
    model, x, context, batch = in_dtype(ECGraphNet(5), *make_batch(graphs, 5), torch.float64)
    assert_same(outputs_and_gradients(model, x, context, batch, shared=True),
                outputs_and_gradients(model, x, context, batch, shared=False), 1e-12)


def test_shared_topology_path_equals_reference_in_float32():
    """In float32 the sums run in another order, so gradients are compared relative to each
    tensor's largest entry."""
    torch.manual_seed(0)
    model, x, context, batch = in_dtype(ECGraphNet(5), *make_batch(4, 5), torch.float32)
    assert_same(outputs_and_gradients(model, x, context, batch, shared=True),
                outputs_and_gradients(model, x, context, batch, shared=False), 1e-5)


def flat(result):
    displacement, force, gradients = result
    return [displacement.double(), force.double()] + [g.double() for g in gradients]


def error(result, truth) -> float:
    return max(float((a - b).abs().max()) for a, b in zip(flat(result), flat(truth)))


@pytest.mark.parametrize("graphs", [4, 20, 33])
def test_float32_error_of_the_fast_path_is_that_of_float32_rounding(graphs):
    """Against the float64 result, the fast path's float32 error is no larger than what float32
    rounding does to the reference itself. Some batches sit where the loss is ill-conditioned
    (with 33 graphs here, a 1-ulp change of the input moves gradients by ~1e-3 in the reference
    too, about every second perturbation): no reimplementation can promise 1e-5 there, so the
    yardstick is the reference's largest error over 16 fixed 1-ulp perturbations of its input."""
    torch.manual_seed(0)
    network = ECGraphNet(5)
    x, context, batch = make_batch(graphs, 5)
    truth = outputs_and_gradients(*in_dtype(copy.deepcopy(network), x, context, batch, torch.float64), shared=False)
    model, x32, context32, batch32 = in_dtype(network, x, context, batch, torch.float32)
    fast_error = error(outputs_and_gradients(model, x32, context32, batch32, shared=True), truth)
    reference_errors = [error(outputs_and_gradients(model, x32, context32, batch32, shared=False), truth)]
    generator = torch.Generator().manual_seed(1)
    for _ in range(16):
        nudged = x32 * (1 + 1.2e-7 * torch.randn(x32.shape, generator=generator))  # ~1 ulp
        nudged_batch = batch32.clone()
        nudged_batch.x = nudged.reshape(-1, nudged.shape[-1])
        reference_errors.append(error(outputs_and_gradients(model, nudged, context32, nudged_batch, shared=False), truth))
    assert fast_error <= max(1e-5, 2 * max(reference_errors)), (fast_error, reference_errors)


def test_relabelling_nodes_permutes_the_outputs():
    torch.manual_seed(0)
    model = ECGraphNet(1)
    x, context, _ = make_batch(1, 1)
    permutation = torch.randperm(16, generator=torch.Generator().manual_seed(1))
    inverse = torch.argsort(permutation)
    relabelled_edges = inverse[EDGES]  # node old → new label
    disp, force = model(x, EDGES, context)
    disp_p, force_p = model(x[:, permutation], relabelled_edges, context)
    torch.testing.assert_close(disp_p, disp[:, permutation], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(force_p, force, atol=1e-5, rtol=1e-5)


def test_the_context_reaches_the_force_prediction():
    torch.manual_seed(0)
    model = ECGraphNet(2)
    x, context, _ = make_batch(1, 2)
    _, force = model(x, EDGES, context)
    _, other = model(x, EDGES, context + 1.0)
    assert not torch.allclose(force, other)


def test_the_layer_order_the_kernels_read_is_what_mlp_builds():
    from torch import nn

    from elastic_context.models.fused import feature_major_mlp
    from elastic_context.models.gnn import MESSAGE_REST
    from elastic_context.models.mlp import ONE_HIDDEN_LAYER_NORMED, mlp

    assert tuple(type(layer) for layer in mlp(7, (16,), 3, layer_norm=True)) == ONE_HIDDEN_LAYER_NORMED
    block = ECGraphNet(1).blocks[0]
    assert tuple(type(layer) for layer in block.message_rest) == MESSAGE_REST
    reordered = nn.Sequential(nn.Linear(7, 16), nn.LayerNorm(16), nn.ReLU(), nn.Linear(16, 3))
    with pytest.raises(TypeError, match="expected layers Linear → ReLU → LayerNorm → Linear, got Linear → LayerNorm"):
        feature_major_mlp(reordered, torch.zeros(7, 16, 2), kernel=False)
    block.message_rest = nn.Sequential(nn.LayerNorm(16), nn.ReLU(), nn.Linear(16, 16))
    with pytest.raises(TypeError, match="expected layers ReLU → LayerNorm → Linear"):
        block(torch.zeros(16, 16, 2), *EDGES, torch.zeros(16, 2), torch.ones(16), False)
