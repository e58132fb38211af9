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
    """Fused Adam on one buffer, with the same numbers as per-tensor Adam.

    Every parameter is a view of the buffer, and `zero_grad` makes every parameter's `.grad` a
    view of one gradient buffer (zeroed in place), so backward accumulates straight into it and
    the step is one kernel. Callers that reset module gradients themselves (Lightning sets them to
    None before training) break those views; `step` notices and gathers the gradients instead.
    """

    def __init__(self, parameters: Iterable[nn.Parameter], lr: float):
        self._module_parameters = [p for p in parameters if p.requires_grad]
        self._buffer = flatten_parameters(self._module_parameters)
        super().__init__([self._buffer], lr=lr, fused=True)
        self._grad_buffer = torch.zeros_like(self._buffer)
        self._grad_views = []
        offset = 0
        for p in self._module_parameters:
            self._grad_views.append(self._grad_buffer[offset:offset + p.numel()].view_as(p))
            offset += p.numel()
        self._buffer.grad = self._grad_buffer

    def zero_grad(self, set_to_none: bool = True) -> None:
        self._grad_buffer.zero_()
        for p, view in zip(self._module_parameters, self._grad_views):
            p.grad = view

    def step(self, closure=None):
        loss = None
        if closure is not None:  # Lightning passes zero_grad + forward + backward as the closure
            with torch.enable_grad():
                loss = closure()
        if any(p.grad is not view for p, view in zip(self._module_parameters, self._grad_views)):
            with torch.no_grad():  # gradients landed elsewhere: gather them
                self._grad_buffer.copy_(torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1)
                                                   for p in self._module_parameters]))
        self._buffer.grad = self._grad_buffer
        return super().step()
