"""The flat-buffer optimizer step does exactly what the per-tensor step does."""

import copy

import pytest
import torch

from elastic_context.models.gnn import ECGraphNet
from elastic_context.sim.mesh import grid_edges
from elastic_context.training.flat_parameters import flatten_parameters

EDGES = torch.as_tensor(grid_edges(4))


def train_steps(model, optimizer, zero_grad, steps: int = 3):
    generator = torch.Generator().manual_seed(0)
    for _ in range(steps):
        x = torch.randn(5, 16, 7, generator=generator)
        context = torch.randn(5, 2, generator=generator)
        zero_grad()
        displacement, force = model.forward_shared(x, EDGES, context)
        (displacement.square().mean() + force.square().mean()).backward()
        optimizer.step()


def test_adam_on_the_flat_buffer_equals_adam_per_tensor_exactly():
    torch.manual_seed(0)
    per_tensor = ECGraphNet(n_ec=2)
    flat_model = copy.deepcopy(per_tensor)
    optimizer = torch.optim.Adam(per_tensor.parameters(), lr=3e-3, fused=True)
    train_steps(per_tensor, optimizer, optimizer.zero_grad)

    buffer = flatten_parameters(flat_model.parameters())
    flat_optimizer = torch.optim.Adam([buffer], lr=3e-3, fused=True)
    train_steps(flat_model, flat_optimizer, lambda: flat_optimizer.zero_grad(set_to_none=False))

    for (name, a), b in zip(per_tensor.named_parameters(), flat_model.parameters()):
        assert torch.equal(a, b), name
        assert torch.equal(a.grad, b.grad), name
    assert buffer.numel() == sum(p.numel() for p in per_tensor.parameters())


def test_parameters_become_views_of_the_buffer_with_their_values_kept():
    layer = torch.nn.Linear(3, 2)
    before = [p.detach().clone() for p in layer.parameters()]
    buffer = flatten_parameters(layer.parameters())
    assert torch.equal(buffer.detach(), torch.cat([b.reshape(-1) for b in before]))
    with torch.no_grad():
        buffer.add_(1.0)
    assert torch.equal(layer.weight, before[0] + 1.0) and torch.equal(layer.bias, before[1] + 1.0)


def test_mixed_dtypes_are_refused():
    with pytest.raises(ValueError, match="one dtype"):
        flatten_parameters([torch.nn.Parameter(torch.zeros(2)), torch.nn.Parameter(torch.zeros(2, dtype=torch.float64))])
