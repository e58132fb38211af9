"""Fused C++ kernels for the shared-topology GNN path (csrc/fused.cpp), compiled on first use.

Tensors are feature-major: a node tensor is (H, V, B) (feature, node, graph), so the kernels
vectorise across the graphs of a batch (LayerNorm's sums over 16 features become vertical adds)
and a linear layer over all nodes is one (H_out × H_in) @ (H_in × V·B) product.

- `message_block`: Σ_{s ∈ N(i)} LayerNorm(ReLU(W_i h_i + b_i + W_c c + W_s h_s)) for every node
  i of every graph: Ψ up to its last layer. In eager PyTorch this is two products, a gather, adds,
  ReLU, LayerNorm and a scatter, each a pass over a per-edge (H, E, B) tensor, forward and
  backward; the kernel does it in one pass over the edges (grouped by target), computes the node
  projections per tile in cache, and recomputes per-edge values in the backward instead of
  storing them.
- `update_block`: h + Φ(...): Ψ's last layer folded into Φ's first (one 16 × 16 product), the
  ReLU → LayerNorm and Φ's last layer, in one pass over the nodes.
- `feature_major_mlp`: the encoders and heads, Linear → ReLU → LayerNorm → Linear as one node.

Each is one autograd node; the backward returns the gradient of every parameter. Without the
kernels (see below) each function runs the same algebra in eager PyTorch.

Build: `torch.utils.cpp_extension` with the machine's g++ (45-50 s of one core, once per machine
and source version; `make install` builds it beside its bytecode compile). The shared library is
cached under $ELASTIC_CONTEXT_KERNEL_DIR (default ~/.cache/elastic-context/kernels), named by a hash
of the source, the flags, the torch version and the CPU (it is compiled for this CPU's vector
instructions).
Each build runs in its own temporary folder and the finished library is moved into place with one
rename, so a build killed half-way never leaves a library that a later run would trust. One process
builds at a time: the others wait on a file lock (which the OS releases when its holder dies, where
torch's own build cache waits forever on the lock of a killed build) and then load its library, so
two stages that start together on a new machine compile once.

Which path runs is decided once per call, in `ECGraphNet.forward` (models/gnn.py), by
`uses_kernel`. Set ELASTIC_CONTEXT_FUSED=0 to use the eager path instead; if the kernel cannot be
built (no compiler), the eager path is used with one warning. Both give the same numbers to float rounding
(tests/test_gnn.py).
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import importlib.util
import os
import platform
import shutil
import sys
import tempfile
import warnings
from pathlib import Path

import torch
from torch import nn

from elastic_context.models.mlp import ONE_HIDDEN_LAYER_NORMED, check_layer_order

SOURCE = Path(__file__).with_name("csrc") / "fused.cpp"
MAX_HIDDEN = 64  # fused.cpp's kMaxHidden: its tiles live on the stack; wider models run the eager path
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
    search_path = os.environ.get("PATH", "")
    # ninja (a dependency) lives beside this interpreter, which need not be on PATH (make test)
    os.environ["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), search_path])
    try:
        load(MODULE_NAME, [str(SOURCE)], extra_cflags=CFLAGS, extra_ldflags=["-fopenmp"],
             build_directory=str(build), verbose=False)
        os.replace(build / f"{MODULE_NAME}.so", path)
    finally:
        os.environ["PATH"] = search_path
        shutil.rmtree(build, ignore_errors=True)


def built_library(path: Path) -> Path:
    """`path`, built first unless it is there; a process that finds another building waits for it."""
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path.parent / ".build.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not path.is_file():  # not built while this process waited
                build_library(path)
    return path


@functools.cache
def compiled_kernel():
    """The compiled module, or None when disabled or unbuildable (then the eager path runs)."""
    if os.environ.get("ELASTIC_CONTEXT_FUSED", "1") == "0":
        return None
    try:
        return _import_library(built_library(library_path()))
    except Exception as error:  # no compiler, no headers, read-only cache: run eager, say so once
        warnings.warn(f"fused kernels unavailable ({type(error).__name__}: {str(error)[:200]}); "
                      "using the eager path", RuntimeWarning, stacklevel=2)
        return None


def fused_available() -> bool:
    return compiled_kernel() is not None


@functools.cache
def _warn_too_wide(hidden: int) -> None:
    warnings.warn(f"fused kernels serve widths up to {MAX_HIDDEN}; hidden = {hidden} runs the eager path",
                  RuntimeWarning, stacklevel=3)


def uses_kernel(x: torch.Tensor, hidden: int) -> bool:
    """Whether `x` of a model `hidden` units wide runs through the fused kernels: CPU tensors, when
    the kernels are built and serve that width. The kernels are CPU code; tensors on a GPU take the
    eager path (the device is checked first, so a GPU run never compiles them)."""
    if x.device.type != "cpu" or compiled_kernel() is None:
        return False
    if hidden > MAX_HIDDEN:
        _warn_too_wide(hidden)
        return False
    return True


def numerics(fused: bool) -> dict[str, str]:
    """The arithmetic a run's float32 numbers come from (MLflow tags): the fused kernels with their
    build flags, or eager PyTorch; and the torch thread count. Results differ between the two
    paths, between build flags and between thread counts."""
    return {"numerics.path": "fused" if fused else "eager", "numerics.cflags": " ".join(CFLAGS) if fused else "none",
            "numerics.threads": str(torch.get_num_threads())}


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


def matmul(weight: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """weight (H_out, H_in) applied to a feature-major x (H_in, ...) → (H_out, ...): one product."""
    return (weight @ x.reshape(x.shape[0], -1)).view(weight.shape[0], *x.shape[1:])


def eager_relu_layer_norm(x: torch.Tensor, norm: nn.LayerNorm) -> torch.Tensor:
    """norm(ReLU(x)) over the features (dim 0) of a feature-major x."""
    return norm(torch.relu(x).movedim(0, -1)).movedim(-1, 0)


def message_block(h: torch.Tensor, c: torch.Tensor, first_i: nn.Linear, first_s: nn.Linear, first_c: nn.Linear,
                  norm: nn.LayerNorm, source: torch.Tensor, target: torch.Tensor, kernel: bool) -> torch.Tensor:
    """Σ over incoming edges of norm(ReLU(W_i·h_i + b_i + W_c·c + W_s·h_s)), (H, V, B): Ψ up to its
    last (linear) layer. h: (H, V, B); c: (H, B), the encoded context of each graph;
    source, target: (E,) int64, shared by all B graphs; kernel: the fused kernel, else eager."""
    if kernel:
        return _MessageBlock.apply(h, first_i.weight, first_s.weight, first_i.bias, first_c.weight, c, norm.weight,
                                   norm.bias, source, target, norm.eps)
    receiver = matmul(first_i.weight, h) + torch.addmm(first_i.bias.unsqueeze(1), first_c.weight, c).unsqueeze(1)
    pre = receiver.index_select(1, target) + matmul(first_s.weight, h).index_select(1, source)  # (H, E, B)
    return torch.zeros_like(h).index_add_(1, target, eager_relu_layer_norm(pre, norm))


def update_block(h: torch.Tensor, summed: torch.Tensor, last: nn.Linear, first: nn.Linear, norm: nn.LayerNorm,
                 second: nn.Linear, degree: torch.Tensor, kernel: bool) -> torch.Tensor:
    """h + Φ(last applied to each of the deg_i summed messages): the residual update, (H, V, B).

    Φ's first layer after Ψ's last: U1 (W Σ_s z + deg·b) + u1 = (U1 W) Σ_s z + (deg·U1 b + u1).
    summed: (H, V, B); degree: (V,); kernel: the fused kernel, else eager."""
    if kernel:
        return _UpdateBlock.apply(h, summed, first.weight, last.weight, last.bias, first.bias, degree, second.weight,
                                  second.bias, norm.weight, norm.bias, norm.eps)
    shift = torch.outer(first.weight @ last.bias, degree) + first.bias.unsqueeze(1)  # (H, V)
    hidden = eager_relu_layer_norm(matmul(first.weight @ last.weight, summed) + shift.unsqueeze(-1), norm)
    return h + (matmul(second.weight, hidden) + second.bias.view(-1, 1, 1))


def feature_major_mlp(layers: nn.Sequential, x: torch.Tensor, kernel: bool) -> torch.Tensor:
    """An `mlp(hidden=(H,), layer_norm=True)` (Linear → ReLU → LayerNorm → Linear, mlp.py's
    layer order) on a feature-major x (I, V, B) or (I, B); same parameters; with `kernel`, one
    fused autograd node, else eager."""
    first, relu, norm, second = check_layer_order(layers, ONE_HIDDEN_LAYER_NORMED)
    nodes = x if x.dim() == 3 else x.unsqueeze(1)  # (I, V, B)
    if kernel:
        out = _MLP.apply(nodes, first.weight, first.bias, norm.weight, norm.bias, second.weight, second.bias, norm.eps)
    else:
        hidden = eager_relu_layer_norm(matmul(first.weight, nodes) + first.bias.view(-1, 1, 1), norm)
        out = matmul(second.weight, hidden) + second.bias.view(-1, 1, 1)
    return out if x.dim() == 3 else out.squeeze(1)
