"""Fused C++ kernels for the shared-topology GNN path (csrc/fused.cpp), compiled on first use.

Tensors are feature-major: a node tensor is (H, V, B) (feature, node, graph), so that a linear
layer is one (H_out × H_in) @ (H_in × V·B) product and the kernels vectorise across the graphs of
a batch (LayerNorm's sums over 16 features become vertical adds).

- `edge_message_sum`: summed[:, i, b] = Σ_{s ∈ N(i)} LayerNorm(ReLU(receiver[:, i, b] + c[:, b] + sender[:, s, b])),
  what `ProcessorBlock.forward_shared` needs from the edges. In eager PyTorch it is a gather, adds,
  ReLU, LayerNorm and a scatter, each a pass over an (E, B, H) tensor, forward and backward; the
  kernel does it in one pass without any per-edge tensor and recomputes the per-edge values in
  the backward instead of storing them.
- `relu_layer_norm`: LayerNorm(ReLU(x)) over the features, the hidden layer of every MLP
  (`feature_major_mlp`). PyTorch's CPU LayerNorm is slow on rows of 16 features.
- `node_update`: Φ with its residual, h + U2·LayerNorm(ReLU(M·s + shift)) + u2, in one pass over
  the nodes (two 16 × 16 products per node done in the kernel, not as separate matrix products).

Build: `torch.utils.cpp_extension` with the machine's g++ (~25 s, once per machine and source
version). The shared library is cached under $ELASTIC_CONTEXT_KERNEL_DIR (default
~/.cache/elastic-context/kernels), named by a hash of the source, the flags, the torch version
and the CPU (it is compiled for this CPU's vector instructions).
Each build runs in its own temporary folder and the finished library is moved into place with one
rename, so a build killed half-way, or two processes building at once, never leave a library that
a later run would trust (torch's own build cache waits forever on the lock of a killed build).

Set ELASTIC_CONTEXT_FUSED=0 to use the eager path instead; if the kernel cannot be built (no
compiler), the eager path is used with one warning. Both give the same numbers to float rounding
(tests/test_gnn.py).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import platform
import shutil
import tempfile
import warnings
from pathlib import Path

import torch
from torch import nn

SOURCE = Path(__file__).with_name("csrc") / "fused.cpp"
MODULE_NAME = "elastic_context_fused"
# -fno-trapping-math lets g++ turn the ReLU mask into a vector select, -fno-math-errno lets it
# vectorise sqrt (neither changes a result: errno and FP traps are never read); -march=native with
# 512-bit vectors where the CPU has them (a tile of 16 float lanes is one register);
# -ffp-contract=fast fuses multiply-adds (the in-kernel 16 × 16 products are a third of the work).
# Results are deterministic on a machine; the library is built for this CPU, so its cache key
# includes the CPU's model and flags (library_path).
CFLAGS = ["-O3", "-fopenmp", "-fno-trapping-math", "-fno-math-errno", "-march=native", "-mprefer-vector-width=512",
          "-ffp-contract=fast"]


def kernel_dir() -> Path:
    default = Path.home() / ".cache" / "elastic-context" / "kernels"
    return Path(os.environ.get("ELASTIC_CONTEXT_KERNEL_DIR", default))


def cpu_identity() -> bytes:
    """The CPU's model name and feature flags (what -march=native compiles for), as bytes."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor().encode()
    wanted = [line for line in lines if line.startswith(("model name", "flags"))]
    return "\n".join(sorted(set(wanted))).encode()


def library_path() -> Path:
    key = hashlib.sha256()
    key.update(SOURCE.read_bytes())
    key.update(" ".join(CFLAGS).encode())
    key.update(torch.__version__.encode())
    key.update(cpu_identity())
    return kernel_dir() / f"{MODULE_NAME}-{key.hexdigest()[:16]}.so"


def _import_library(path: Path):
    spec = importlib.util.spec_from_file_location(MODULE_NAME, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build_library(path: Path) -> None:
    from torch.utils.cpp_extension import load  # imports setuptools machinery: only when building

    path.parent.mkdir(parents=True, exist_ok=True)
    build = Path(tempfile.mkdtemp(prefix=".build-", dir=path.parent))
    try:
        load(MODULE_NAME, [str(SOURCE)], extra_cflags=CFLAGS, extra_ldflags=["-fopenmp"],
             build_directory=str(build), verbose=False)
        os.replace(build / f"{MODULE_NAME}.so", path)
    finally:
        shutil.rmtree(build, ignore_errors=True)


@functools.cache
def compiled_kernel():
    """The compiled module, or None when disabled or unbuildable (then the eager path runs)."""
    if os.environ.get("ELASTIC_CONTEXT_FUSED", "1") == "0":
        return None
    path = library_path()
    try:
        if not path.is_file():
            build_library(path)
        return _import_library(path)
    except Exception as error:  # no compiler, no headers, read-only cache: run eager, say so once
        warnings.warn(f"fused kernels unavailable ({type(error).__name__}: {str(error)[:200]}); "
                      "using the eager path", RuntimeWarning, stacklevel=2)
        return None


def fused_available() -> bool:
    return compiled_kernel() is not None


class _EdgeMessageSum(torch.autograd.Function):
    @staticmethod
    def forward(ctx, projected, context, weight, bias, source, target, eps):
        projected, context = projected.contiguous(), context.contiguous()
        ctx.save_for_backward(projected, context, weight, bias, source, target)
        ctx.eps = eps
        return compiled_kernel().edge_message_forward(projected, context, weight, bias, source, target, eps)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_summed):
        d_projected, d_context, d_weight, d_bias = compiled_kernel().edge_message_backward(
            grad_summed, *ctx.saved_tensors, ctx.eps)
        return d_projected, d_context, d_weight, d_bias, None, None, None


class _ReluLayerNorm(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, node_shift, weight, bias, eps):
        x = x.contiguous()
        shift = node_shift.contiguous() if node_shift is not None else x.new_empty(0)
        ctx.save_for_backward(x, shift, weight, bias)
        ctx.eps, ctx.shifted = eps, node_shift is not None
        return compiled_kernel().relu_layer_norm_forward(x, shift, weight, bias, eps)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out):
        d_x, d_shift, d_weight, d_bias = compiled_kernel().relu_layer_norm_backward(
            grad_out, *ctx.saved_tensors, ctx.eps)
        return d_x, d_shift if ctx.shifted else None, d_weight, d_bias, None


class _MLP(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, U1, b1, ln_w, ln_b, U2, b2, eps):
        out, pre, y = compiled_kernel().mlp_forward(x.contiguous(), U1, b1, ln_w, ln_b, U2, b2, eps)
        ctx.save_for_backward(x, pre, y, U1, b1, ln_w, ln_b, U2)
        ctx.eps = eps
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out):
        d_x, *grads = compiled_kernel().mlp_backward(grad_out, *ctx.saved_tensors, ctx.needs_input_grad[0], ctx.eps)
        return (d_x if ctx.needs_input_grad[0] else None, *grads, None)


class _MessageBlock(torch.autograd.Function):
    @staticmethod
    def forward(ctx, h, W_i, W_s, b_i, W_c, c, ln_w, ln_b, source, target, eps):
        inputs = [t.contiguous() for t in (h, W_i, W_s, b_i, W_c, c, ln_w, ln_b, source, target)]
        ctx.save_for_backward(*inputs)
        ctx.eps = eps
        return compiled_kernel().message_block_forward(*inputs, eps)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_summed):
        grads = compiled_kernel().message_block_backward(grad_summed.contiguous(), *ctx.saved_tensors, ctx.eps)
        return (*grads, None, None, None)


class _UpdateBlock(torch.autograd.Function):
    @staticmethod
    def forward(ctx, h, s, U1, W, b, u1, degree, U2, u2, ln_w, ln_b, eps):
        inputs = [t.contiguous() for t in (s, U1, W, b, u1, degree, U2, u2, ln_w, ln_b)]
        ctx.save_for_backward(*inputs)
        ctx.eps = eps
        return compiled_kernel().update_block_forward(h.contiguous(), *inputs, eps)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out):
        d_s, d_U1, d_W, d_b, d_u1, d_U2, d_u2, d_ln_w, d_ln_b = compiled_kernel().update_block_backward(
            grad_out.contiguous(), *ctx.saved_tensors, ctx.eps)
        return grad_out, d_s, d_U1, d_W, d_b, d_u1, None, d_U2, d_u2, d_ln_w, d_ln_b, None


class _EdgeBlock(torch.autograd.Function):
    @staticmethod
    def forward(ctx, h, projection, context, weight, bias, source, target, eps):
        h, projection, context = h.contiguous(), projection.contiguous(), context.contiguous()
        ctx.save_for_backward(h, projection, context, weight, bias, source, target)
        ctx.eps = eps
        return compiled_kernel().edge_block_forward(h, projection, context, weight, bias, source, target, eps)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_summed):
        d_h, d_projection, d_context, d_weight, d_bias = compiled_kernel().edge_block_backward(
            grad_summed, *ctx.saved_tensors, ctx.eps)
        return d_h, d_projection, d_context, d_weight, d_bias, None, None, None


class _NodeUpdate(torch.autograd.Function):
    @staticmethod
    def forward(ctx, h, summed, shift, product, second_weight, second_bias, norm_weight, norm_bias, eps):
        h, summed, shift = h.contiguous(), summed.contiguous(), shift.contiguous()
        product, second_weight = product.contiguous(), second_weight.contiguous()
        ctx.save_for_backward(summed, shift, product, second_weight, second_bias, norm_weight, norm_bias)
        ctx.eps = eps
        return compiled_kernel().node_update_forward(h, summed, shift, product, second_weight, second_bias,
                                                     norm_weight, norm_bias, eps)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out):
        grads = compiled_kernel().node_update_backward(grad_out, *ctx.saved_tensors, ctx.eps)
        return (grad_out, *grads, None)  # d h = d out: the residual


def node_update(h: torch.Tensor, summed: torch.Tensor, shift: torch.Tensor, product: torch.Tensor,
                second: nn.Linear, norm: nn.LayerNorm) -> torch.Tensor:
    """h + second(norm(ReLU(product · summed + shift))): Φ with its residual, feature-major.

    h, summed: (H, V, B); shift: (H, V); product: (H, H), Φ's first layer folded with Ψ's last."""
    if compiled_kernel() is None:
        return h + linear(second, relu_layer_norm(matmul(product, summed), norm, shift))
    return _NodeUpdate.apply(h, summed, shift, product, second.weight, second.bias, norm.weight, norm.bias, norm.eps)


def message_block(h: torch.Tensor, c: torch.Tensor, first_i: nn.Linear, first_s: nn.Linear, first_c: nn.Linear,
                  norm: nn.LayerNorm, source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Σ over incoming edges of norm(ReLU(W_i·h_i + b_i + W_c·c + W_s·h_s)), (H, V, B): Ψ up to its
    last (linear) layer. h: (H, V, B); c: (H, B), the encoded context of each graph."""
    if compiled_kernel() is None:
        per_graph = torch.addmm(first_i.bias.unsqueeze(1), first_c.weight, c)  # (H, B)
        projection = torch.cat([first_i.weight, first_s.weight])  # (2H, H)
        return projected_message_sum(h, projection, per_graph, norm, source, target)
    return _MessageBlock.apply(h, first_i.weight, first_s.weight, first_i.bias, first_c.weight, c, norm.weight,
                               norm.bias, source, target, norm.eps)


def update_block(h: torch.Tensor, summed: torch.Tensor, last: nn.Linear, first: nn.Linear, norm: nn.LayerNorm,
                 second: nn.Linear, degree: torch.Tensor) -> torch.Tensor:
    """h + Φ(last(summed) with deg·b): the residual update of a block, (H, V, B).

    Φ's first layer after Ψ's last: U1 (W Σ_s z + deg·b) + u1 = (U1 W) Σ_s z + (deg·U1 b + u1)."""
    if compiled_kernel() is None:
        product = first.weight @ last.weight  # (H, H)
        shift = torch.outer(first.weight @ last.bias, degree) + first.bias.unsqueeze(1)  # (H, V)
        return node_update(h, summed, shift, product, second, norm)
    return _UpdateBlock.apply(h, summed, first.weight, last.weight, last.bias, first.bias, degree, second.weight,
                              second.bias, norm.weight, norm.bias, norm.eps)


def projected_message_sum(h: torch.Tensor, projection: torch.Tensor, context: torch.Tensor, norm: nn.LayerNorm,
                          source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """`edge_message_sum` of [W_i·h ; W_s·h] with the projection done inside the kernel, (H, V, B).

    h: (H, V, B); projection: (2H, H) = [W_i ; W_s]; context: (H, B)."""
    if compiled_kernel() is None:
        return edge_message_sum(matmul(projection, h), context, norm, source, target)
    return _EdgeBlock.apply(h, projection, context, norm.weight, norm.bias, source, target, norm.eps)


def edge_message_sum(projected: torch.Tensor, context: torch.Tensor, norm: nn.LayerNorm,
                     source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Σ over incoming edges of LayerNorm(ReLU(receiver[target] + context + sender[source])), (H, V, B).

    projected: (2H, V, B) = [receiver ; sender]; context: (H, B), one column per graph;
    source, target: (E,) int64, shared by all B graphs."""
    if compiled_kernel() is not None:
        return _EdgeMessageSum.apply(projected, context, norm.weight, norm.bias, source, target, norm.eps)
    receiver, sender = projected.chunk(2, dim=0)  # (H, V, B) each
    pre = (receiver + context.unsqueeze(1)).index_select(1, target) + sender.index_select(1, source)  # (H, E, B)
    z = norm(torch.relu_(pre).movedim(0, -1)).movedim(-1, 0)  # (H, E, B)
    return torch.zeros_like(receiver).index_add_(1, target, z)  # (H, V, B)


def relu_layer_norm(x: torch.Tensor, norm: nn.LayerNorm, node_shift: torch.Tensor | None = None) -> torch.Tensor:
    """norm(ReLU(x + node_shift)) over the features of a feature-major x: (H, V, B) with an optional
    per-node shift (H, V) broadcast over the graphs, or (H, B) without one."""
    nodes = x if x.dim() == 3 else x.unsqueeze(1)  # (H, V, B)
    if compiled_kernel() is None:
        pre = nodes if node_shift is None else nodes + node_shift.unsqueeze(-1)
        out = norm(torch.relu(pre).movedim(0, -1)).movedim(-1, 0)
    else:
        out = _ReluLayerNorm.apply(nodes, node_shift, norm.weight, norm.bias, norm.eps)
    return out.view(x.shape)


def matmul(weight: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """weight (H_out, H_in) applied to a feature-major x (H_in, ...) → (H_out, ...): one product."""
    return (weight @ x.reshape(x.shape[0], -1)).view(weight.shape[0], *x.shape[1:])


def linear(layer: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    """layer(x) for a feature-major x (H_in, ...) → (H_out, ...)."""
    if layer.bias is None:
        return matmul(layer.weight, x)
    out = torch.addmm(layer.bias.unsqueeze(1), layer.weight, x.reshape(x.shape[0], -1))  # (H_out, N)
    return out.view(layer.out_features, *x.shape[1:])


def node_bias(bias: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """A per-feature bias (H,) as the per-node shift (H, V) of a feature-major x (·, V, B) or (·, B)."""
    nodes = x.shape[1] if x.dim() == 3 else 1
    return bias.unsqueeze(1).expand(-1, nodes)


def feature_major_mlp(layers: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """An `mlp(..., layer_norm=True)` on a feature-major x (H_in, ...), same parameters. The
    one-hidden-layer form used here (Linear → ReLU → LayerNorm → Linear) is one fused autograd
    node; otherwise each Linear → ReLU → LayerNorm runs as one product and one fused kernel."""
    modules = list(layers)
    single_hidden = (len(modules) == 4 and isinstance(modules[0], nn.Linear) and isinstance(modules[1], nn.ReLU)
                     and isinstance(modules[2], nn.LayerNorm) and isinstance(modules[3], nn.Linear)
                     and modules[0].bias is not None and modules[3].bias is not None)
    if single_hidden and compiled_kernel() is not None:
        first, _, norm, second = modules
        nodes = x if x.dim() == 3 else x.unsqueeze(1)  # (I, V, B)
        out = _MLP.apply(nodes, first.weight, first.bias, norm.weight, norm.bias, second.weight, second.bias, norm.eps)
        return out if x.dim() == 3 else out.squeeze(1)
    index = 0
    while index < len(modules):
        module = modules[index]
        fusable = (isinstance(module, nn.Linear) and index + 2 < len(modules)
                   and isinstance(modules[index + 1], nn.ReLU) and isinstance(modules[index + 2], nn.LayerNorm))
        if fusable:
            pre = matmul(module.weight, x)
            shift = node_bias(module.bias, pre) if module.bias is not None else None
            x = relu_layer_norm(pre, modules[index + 2], shift)
            index += 3
        elif isinstance(module, nn.Linear):
            x = linear(module, x)
            index += 1
        else:
            raise TypeError(f"feature_major_mlp: no feature-major form for {type(module).__name__} at {index}")
    return x
