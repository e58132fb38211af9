"""Adam over one contiguous buffer holding all of a model's parameters: the step is one kernel.

The EC-GNN has 136 small parameter tensors; a (fused) Adam step over them costs more in
per-tensor bookkeeping than in arithmetic. Adam is elementwise, so running it once over a buffer
that holds every parameter gives the same numbers as running it per tensor
(tests/test_flat_parameters.py checks this exactly, through Lightning too).
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn


def flatten_parameters(parameters: list[nn.Parameter]) -> nn.Parameter:
    """Moves the parameters' values into one buffer (each parameter becomes a view of it) and
    returns the buffer as a Parameter: updating the buffer in place updates every parameter."""
    if not parameters:
        raise ValueError("flatten_parameters: no trainable parameters")
    if len({(p.dtype, p.device) for p in parameters}) != 1:
        raise ValueError("flatten_parameters: parameters must share one dtype and device")
    flat = torch.cat([p.detach().reshape(-1) for p in parameters])
    offset = 0
    for p in parameters:
        p.data = flat[offset:offset + p.numel()].view_as(p)
        offset += p.numel()
    return nn.Parameter(flat)  # shares flat's storage


class FlatAdam(torch.optim.Adam):
    """Fused Adam on one buffer: each step gathers the parameters' gradients into it (one cat),
    updates it in one kernel (the parameters are views of it), and clears the parameters'
    gradients, so the next backward starts from none whoever zeroes what in between (Lightning
    resets module gradients to None on its own). No gradient accumulation across steps."""

    def __init__(self, parameters: Iterable[nn.Parameter], lr: float):
        self._module_parameters = [p for p in parameters if p.requires_grad]
        self._buffer = flatten_parameters(self._module_parameters)
        super().__init__([self._buffer], lr=lr, fused=True)

    def step(self, closure=None):
        loss = None
        if closure is not None:  # Lightning passes forward + backward as the closure
            with torch.enable_grad():
                loss = closure()
        with torch.no_grad():
            self._buffer.grad = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1)
                                           for p in self._module_parameters])
        super().step()
        for p in self._module_parameters:
            p.grad = None
        return loss
