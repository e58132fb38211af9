"""Plain multi-layer perceptrons, the building block of every network here."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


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
