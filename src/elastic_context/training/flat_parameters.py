"""One contiguous buffer for all of a model's parameters, so the optimizer step is one kernel.

The EC-GNN has 136 small parameter tensors; a (fused) Adam step over them costs more in
per-tensor bookkeeping than in arithmetic, about a tenth of a training step at batch 32. Adam is
elementwise, so running it once over a buffer that holds every parameter gives the same numbers
as running it per tensor (tests/test_flat_parameters.py checks this exactly).
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn


def flatten_parameters(parameters: Iterable[nn.Parameter]) -> nn.Parameter:
    """Moves the parameters into one buffer (values kept; each becomes a view of it) and returns
    the buffer as a Parameter whose `.grad` holds every parameter's `.grad` as the matching view.

    Backward then accumulates into that gradient buffer in place; so gradients must be zeroed in
    place, `optimizer.zero_grad(set_to_none=False)`, or the views are lost."""
    params = [p for p in parameters if p.requires_grad]
    if not params:
        raise ValueError("flatten_parameters: no trainable parameters")
    if len({(p.dtype, p.device) for p in params}) != 1:
        raise ValueError("flatten_parameters: parameters must share one dtype and device")
    flat = torch.cat([p.detach().reshape(-1) for p in params])
    flat_grad = torch.zeros_like(flat)
    offset = 0
    for p in params:
        size = p.numel()
        p.data = flat[offset:offset + size].view_as(p)
        p.grad = flat_grad[offset:offset + size].view_as(p)
        offset += size
    buffer = nn.Parameter(flat)  # shares flat's storage
    buffer.grad = flat_grad
    return buffer
