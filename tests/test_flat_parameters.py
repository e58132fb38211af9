"""FlatAdam does exactly what per-tensor fused Adam does, with plain loops and through Lightning."""

import copy
from functools import partial

import pytest
import pytorch_lightning as pl
import torch

from elastic_context.models.gnn import ECGraphNet
from elastic_context.models.sim_module import SimForceModule
from elastic_context.sim.mesh import grid_edges
from elastic_context.training.batches import batch_loader, quiet_lightning
from elastic_context.training.flat_parameters import FlatAdam, flatten_parameters

EDGES = torch.as_tensor(grid_edges(4))


def synthetic(graphs: int = 40):
    generator = torch.Generator().manual_seed(0)
    return (torch.randn(graphs, 16, 7, generator=generator), torch.randn(graphs, 2, generator=generator),
            torch.randn(graphs, 16, 3, generator=generator), torch.randn(graphs, generator=generator))


def train_steps(model, optimizer, steps: int = 3):
    x, context, _, _ = synthetic(5 * steps)
    for step in range(steps):
        optimizer.zero_grad()
        displacement, force = model(x[5 * step:5 * step + 5], EDGES, context[5 * step:5 * step + 5])
        (displacement.square().mean() + force.square().mean()).backward()
        optimizer.step()


def assert_same_parameters(a: torch.nn.Module, b: torch.nn.Module):
    for (name, p), q in zip(a.named_parameters(), b.parameters()):
        assert torch.equal(p, q), name


def trained_pair(zero_grad_by_module: bool):
    """(per-tensor Adam model, FlatAdam model) after the same steps from the same weights."""
    torch.manual_seed(0)
    per_tensor = ECGraphNet(2)
    flat = copy.deepcopy(per_tensor)
    train_steps(per_tensor, torch.optim.Adam(per_tensor.parameters(), lr=3e-3, fused=True))
    optimizer = FlatAdam(flat.parameters(), lr=3e-3)
    if zero_grad_by_module:  # what Lightning does: reset the module's gradients to None
        optimizer.zero_grad = lambda: flat.zero_grad(set_to_none=True)
    train_steps(flat, optimizer)
    return per_tensor, flat, optimizer


def test_flat_adam_equals_adam_per_tensor_exactly():
    per_tensor, flat, optimizer = trained_pair(zero_grad_by_module=False)
    assert_same_parameters(per_tensor, flat)
    assert optimizer.param_groups[0]["params"][0].numel() == sum(p.numel() for p in flat.parameters())


def test_gradients_that_bypass_the_views_are_gathered():
    per_tensor, flat, _ = trained_pair(zero_grad_by_module=True)
    assert_same_parameters(per_tensor, flat)


def test_flat_adam_through_lightning_equals_per_tensor_adam_exactly():
    """Lightning steps with a closure and resets module gradients itself: FlatAdam must still
    do exactly what per-tensor Adam does, gradients and all."""
    quiet_lightning()
    tensors = synthetic()
    modules = []
    for optimizer in (partial(FlatAdam, lr=3e-3), partial(torch.optim.Adam, lr=3e-3, fused=True)):
        pl.seed_everything(0, verbose=False)
        module = SimForceModule(ECGraphNet(2), EDGES, context_dim=2, optimizer=optimizer)
        module.fit_normalisers(*tensors)
        before = copy.deepcopy(module.network.state_dict())
        trainer = pl.Trainer(max_epochs=2, accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
                             enable_progress_bar=False, enable_model_summary=False, deterministic=True,
                             limit_val_batches=0)
        trainer.fit(module, train_dataloaders=batch_loader(tensors, 8, seed=0))
        modules.append(module)
        assert any(not torch.equal(before[name], p) for name, p in module.network.state_dict().items())
    assert_same_parameters(modules[0].network, modules[1].network)


def test_parameters_become_views_of_the_buffer_with_their_values_kept():
    layer = torch.nn.Linear(3, 2)
    before = [p.detach().clone() for p in layer.parameters()]
    buffer = flatten_parameters(list(layer.parameters()))
    assert torch.equal(buffer.detach(), torch.cat([b.reshape(-1) for b in before]))
    with torch.no_grad():
        buffer.add_(1.0)
    assert torch.equal(layer.weight, before[0] + 1.0) and torch.equal(layer.bias, before[1] + 1.0)


def test_mixed_dtypes_are_refused():
    with pytest.raises(ValueError, match="one dtype"):
        flatten_parameters([torch.nn.Parameter(torch.zeros(2)), torch.nn.Parameter(torch.zeros(2, dtype=torch.float64))])
