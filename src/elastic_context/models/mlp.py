"""Plain multi-layer perceptrons, the building block of every network here."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


# The layer order of `mlp(in, (H,), out, layer_norm=True)`. The fused kernels (models/fused.py) and
# the GNN's shared-topology path (models/gnn.py) read an mlp's layers by position, so this order
# is a contract: `check_layer_order` enforces it where they unpack, tests/test_gnn.py pins it.
ONE_HIDDEN_LAYER_NORMED = (nn.Linear, nn.ReLU, nn.LayerNorm, nn.Linear)


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, layer_norm: bool = False) -> nn.Sequential:
    """Linear → ReLU (→ LayerNorm) per hidden layer, then a plain linear output layer.

    `layer_norm` follows the paper's GNN (LayerNorm everywhere except the final layer of a block).
    """
    layers: list[nn.Module] = []
    width = in_dim
    for size in hidden:
        layers += [nn.Linear(width, size), nn.ReLU()]
        if layer_norm:
            layers.append(nn.LayerNorm(size))
        width = size
    layers.append(nn.Linear(width, out_dim))
    return nn.Sequential(*layers)


def check_layer_order(layers: nn.Sequential, expected: tuple[type, ...]) -> nn.Sequential:
    """`layers`, if its modules are of the `expected` types in that order; TypeError otherwise."""
    found = tuple(type(layer) for layer in layers)
    if found != expected:
        raise TypeError(f"expected layers {' → '.join(t.__name__ for t in expected)}, "
                        f"got {' → '.join(t.__name__ for t in found)}")
    return layers


class Standardizer(nn.Module):
    """An invertible (x − mean)/std, fitted on the training split and stored with the model."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    @torch.no_grad()
    def fit(self, values: torch.Tensor) -> "Standardizer":
        values = values.reshape(-1, self.mean.numel())
        self.mean.copy_(values.mean(dim=0))
        std = values.std(dim=0, unbiased=False)
        self.std.copy_(torch.where(std > 1e-12, std, torch.ones_like(std)))  # constant columns pass through
        return self

    def forward(self, values: torch.Tensor) -> torch.Tensor:
        return (values - self.mean) / self.std

    def inverse(self, values: torch.Tensor) -> torch.Tensor:
        return values * self.std + self.mean
