// Fused kernels for the EC-GNN on graphs that share one topology (models/fused.py).
//
// Layout: feature-major. A node tensor is (H, V, B): for one feature k and one node v, the B graphs
// of a batch are contiguous. Every loop below runs over a tile of up to kLanes graphs of one node,
// so the compiler vectorises it across graphs, and LayerNorm's sums over the H features are plain
// vertical adds (no horizontal reductions, no per-row latency chains).
//
// Contents (each section starts with a "// §n" line):
//   §1 tile operations: normalise_tile (ReLU → LayerNorm statistics), its backward, the tile loops,
//      edge grouping and fixed-order reductions;
//   §2 relu_layer_norm  LayerNorm(ReLU(x + node_shift)) over the features of x (H, V, B);
//   §3 node_update      h + U2 · LayerNorm(ReLU(M · s + shift)) + u2 (Φ with its residual);
//   §4 edge_block       Σ_{e: target[e] = i} LayerNorm(ReLU(W_i h_i + c + W_s h_source[e])) (Ψ before
//                       its last layer), edges visited grouped by target;
//   §5 entry points message_block and update_block: one autograd node per half of a processor block;
//   §6 entry point mlp: the encoders and heads, one autograd node each;
//   §7 the Python bindings.
//
// Determinism: each tile of graphs is handled by one thread, which visits nodes and edges in a
// fixed order; weight gradients are reduced over per-tile (or per node-chunk) partial sums in a
// fixed order. So results do not depend on the number of threads, and no two threads write one
// element.
//
// Headers: torch::Tensor and its factories (torch/types.h) and the Python bindings (torch/python.h),
// not torch/extension.h, which adds the whole C++ frontend (nn, optim, data) that nothing here uses
// and a fifth of the build's CPU (benchmarks/kernel_build.py).
#include <torch/types.h>
#include <torch/python.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <type_traits>
#include <vector>

// §1 Tile operations.
namespace {

constexpr int64_t kLanes = 16;      // graphs per tile
constexpr int64_t kMaxHidden = 64;  // tiles live on the stack: kMaxHidden × kLanes values

// By value: std::max returns a reference, which g++ will not turn into a vector select.
template <typename scalar_t>
inline scalar_t relu(scalar_t value) {
  return value > scalar_t(0) ? value : scalar_t(0);
}

// A tile's pre-activation: pre[k][j] = a[k·stride_a + j] (+ b[k·stride_b + j]) (+ shift[k·stride_shift]);
// b and shift are optional (nullptr). Edge form: a = the receiver's tile (receiver + context, on
// the stack), b = the sender's rows. Node form: a = x, shift = the per-node shift.
template <typename scalar_t>
struct Pre {
  const scalar_t* a;
  int64_t stride_a;
  const scalar_t* b;
  int64_t stride_b;
  const scalar_t* shift;
  int64_t stride_shift;
};

// After the call: xhat[k][j] = (ReLU(pre) − mean) · rstd, rstd[j], active[k][j] = (pre > 0).
template <typename scalar_t, int64_t kH, int64_t kL>
inline void normalise_tile(const Pre<scalar_t>& pre, int64_t dynamic_H, int64_t lanes, double eps,
                           scalar_t (*xhat)[kLanes], scalar_t (*active)[kLanes], scalar_t* rstd) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  scalar_t mean[kLanes] = {}, variance[kLanes] = {};
  for (int64_t k = 0; k < H; ++k) {
    const scalar_t* a = pre.a + k * pre.stride_a;
    scalar_t* x = xhat[k];
    scalar_t* on = active[k];
    if (pre.b) {
      const scalar_t* b = pre.b + k * pre.stride_b;
#pragma omp simd
      for (int64_t j = 0; j < L; ++j) {
        const scalar_t value = a[j] + b[j];
        on[j] = value > scalar_t(0) ? scalar_t(1) : scalar_t(0);
        x[j] = relu(value);
      }
    } else {
      const scalar_t shift = pre.shift ? pre.shift[k * pre.stride_shift] : scalar_t(0);
#pragma omp simd
      for (int64_t j = 0; j < L; ++j) {
        const scalar_t value = a[j] + shift;
        on[j] = value > scalar_t(0) ? scalar_t(1) : scalar_t(0);
        x[j] = relu(value);
      }
    }
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) mean[j] += x[j];
  }
#pragma omp simd
  for (int64_t j = 0; j < L; ++j) mean[j] /= scalar_t(H);
  for (int64_t k = 0; k < H; ++k) {
    scalar_t* x = xhat[k];
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) {
      x[j] -= mean[j];
      variance[j] += x[j] * x[j];
    }
  }
#pragma omp simd
  for (int64_t j = 0; j < L; ++j) rstd[j] = scalar_t(1) / std::sqrt(variance[j] / scalar_t(H) + scalar_t(eps));
  for (int64_t k = 0; k < H; ++k) {
    scalar_t* x = xhat[k];
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) x[j] *= rstd[j];
  }
}

// acc[k][j] (+)= weight[k]·xhat[k][j] + bias[k]: LayerNorm's affine part.
template <typename scalar_t, int64_t kH, int64_t kL, bool kAccumulate>
inline void affine_tile(scalar_t (*xhat)[kLanes], const scalar_t* weight, const scalar_t* bias, int64_t dynamic_H,
                        int64_t lanes, scalar_t* out, int64_t stride_out) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    scalar_t* o = out + k * stride_out;
    const scalar_t* x = xhat[k];
    const scalar_t w = weight[k], beta = bias[k];
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) {
      const scalar_t z = x[j] * w + beta;
      o[j] = kAccumulate ? o[j] + z : z;
    }
  }
}

// The LayerNorm + ReLU backward of one tile from its forward state (xhat, active, rstd): d pre
// from d out (grad, per feature stride_grad); adds the tile's share of d weight, d bias to
// d_weight[k][j], d_bias[k][j] (per lane, reduced later in a fixed order).
template <typename scalar_t, int64_t kH, int64_t kL>
inline void normalised_backward_tile(const scalar_t (*xhat)[kLanes], const scalar_t (*active)[kLanes],
                                     const scalar_t* rstd, const scalar_t* grad, int64_t stride_grad,
                                     const scalar_t* weight, int64_t dynamic_H, int64_t lanes,
                                     scalar_t (*d_pre)[kLanes], scalar_t (*d_weight)[kLanes],
                                     scalar_t (*d_bias)[kLanes]) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  scalar_t mean_dn[kLanes] = {}, mean_dn_xhat[kLanes] = {};
  for (int64_t k = 0; k < H; ++k) {
    const scalar_t* g = grad + k * stride_grad;
    const scalar_t w = weight[k];
    scalar_t* dn = d_pre[k];  // holds d normed until the second pass
    scalar_t* dw = d_weight[k];
    scalar_t* db = d_bias[k];
    const scalar_t* x = xhat[k];
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) {
      dn[j] = g[j] * w;
      mean_dn[j] += dn[j];
      mean_dn_xhat[j] += dn[j] * x[j];
      dw[j] += g[j] * x[j];
      db[j] += g[j];
    }
  }
#pragma omp simd
  for (int64_t j = 0; j < L; ++j) {
    mean_dn[j] /= scalar_t(H);
    mean_dn_xhat[j] /= scalar_t(H);
  }
  for (int64_t k = 0; k < H; ++k) {
    scalar_t* dn = d_pre[k];
    const scalar_t* x = xhat[k];
    const scalar_t* on = active[k];
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) dn[j] = on[j] * (rstd[j] * (dn[j] - mean_dn[j] - x[j] * mean_dn_xhat[j]));
  }
}

// The same, recomputing the forward state from the pre-activation.
template <typename scalar_t, int64_t kH, int64_t kL>
inline void backward_tile(const Pre<scalar_t>& pre, const scalar_t* grad, int64_t stride_grad, const scalar_t* weight,
                          int64_t dynamic_H, int64_t lanes, double eps, scalar_t (*d_pre)[kLanes],
                          scalar_t (*d_weight)[kLanes], scalar_t (*d_bias)[kLanes]) {
  scalar_t xhat[kMaxHidden][kLanes], active[kMaxHidden][kLanes], rstd[kLanes];
  normalise_tile<scalar_t, kH, kL>(pre, dynamic_H, lanes, eps, xhat, active, rstd);
  normalised_backward_tile<scalar_t, kH, kL>(xhat, active, rstd, grad, stride_grad, weight, dynamic_H, lanes, d_pre,
                                             d_weight, d_bias);
}

template <typename scalar_t, int64_t kH, int64_t kL>
inline void add_tile(const scalar_t (*tile)[kLanes], int64_t dynamic_H, int64_t lanes, scalar_t* into, int64_t stride) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    scalar_t* o = into + k * stride;
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) o[j] += tile[k][j];
  }
}

template <typename scalar_t, int64_t kH, int64_t kL>
inline void store_tile(const scalar_t (*tile)[kLanes], int64_t dynamic_H, int64_t lanes, scalar_t* into, int64_t stride) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    scalar_t* o = into + k * stride;
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) o[j] = tile[k][j];
  }
}

// Calls body(tile, start, full) for the tiles of [0, count), one thread per tile range.
template <typename Body>
void for_each_tile(int64_t count, const Body& body) {
  const int64_t tiles = (count + kLanes - 1) / kLanes;
  at::parallel_for(0, tiles, 1, [&](int64_t begin, int64_t end) {
    for (int64_t t = begin; t < end; ++t) body(t, t * kLanes, std::min(kLanes, count - t * kLanes));
  });
}

// Calls body(kH, kL) with compile-time constants: H = 16 (this project's hidden size) and full
// tiles get fully unrolled code, anything else the generic loops.
template <typename Body>
inline void with_shape(int64_t H, int64_t lanes, const Body& body) {
  using Sixteen = std::integral_constant<int64_t, 16>;
  using Any = std::integral_constant<int64_t, 0>;
  using Full = std::integral_constant<int64_t, kLanes>;
  if (H == 16 && lanes == kLanes) {
    body(Sixteen{}, Full{});
  } else if (H == 16) {
    body(Sixteen{}, Any{});
  } else if (lanes == kLanes) {
    body(Any{}, Full{});
  } else {
    body(Any{}, Any{});
  }
}

// Stable counting sort of the edges by target: edges of node v are order[offsets[v] .. offsets[v+1]).
struct IncomingEdges {
  std::vector<int64_t> offsets, order;
};

IncomingEdges group_by_target(const int64_t* target, int64_t E, int64_t V) {
  IncomingEdges incoming{std::vector<int64_t>(V + 1, 0), std::vector<int64_t>(E)};
  for (int64_t e = 0; e < E; ++e) ++incoming.offsets[target[e] + 1];
  for (int64_t v = 0; v < V; ++v) incoming.offsets[v + 1] += incoming.offsets[v];
  std::vector<int64_t> next(incoming.offsets.begin(), incoming.offsets.end() - 1);
  for (int64_t e = 0; e < E; ++e) incoming.order[next[target[e]]++] = e;
  return incoming;
}

// Sums per-tile, per-lane partials (tiles, H, kLanes) → (H,), sequentially in a fixed order.
at::Tensor reduce_partials(const at::Tensor& partial) {
  const int64_t tiles = partial.size(0), H = partial.size(1);
  auto total = at::zeros({H}, partial.options());
  AT_DISPATCH_FLOATING_TYPES(partial.scalar_type(), "reduce_partials", [&] {
    const scalar_t* in = partial.data_ptr<scalar_t>();
    scalar_t* out = total.data_ptr<scalar_t>();
    for (int64_t t = 0; t < tiles; ++t)
      for (int64_t k = 0; k < H; ++k)
        for (int64_t j = 0; j < kLanes; ++j) out[k] += in[(t * H + k) * kLanes + j];
  });
  return total;
}

// Sums a (C, ...) tensor of partials over its first dimension, sequentially in order: one loop,
// not C tensor ops.
at::Tensor sum_leading(const at::Tensor& partial) {
  const int64_t parts = partial.size(0), size = partial[0].numel();
  auto total = at::empty(partial.sizes().slice(1), partial.options());
  AT_DISPATCH_FLOATING_TYPES(partial.scalar_type(), "sum_leading", [&] {
    const scalar_t* in = partial.data_ptr<scalar_t>();
    scalar_t* out = total.data_ptr<scalar_t>();
    for (int64_t i = 0; i < size; ++i) {
      scalar_t value = 0;
      for (int64_t p = 0; p < parts; ++p) value += in[p * size + i];
      out[i] = value;
    }
  });
  return total;
}

void check_norm(const at::Tensor& weight, const at::Tensor& bias, int64_t H) {
  TORCH_CHECK(weight.dim() == 1 && weight.size(0) == H && bias.sizes() == weight.sizes() && weight.is_contiguous() &&
                  bias.is_contiguous(),
              "LayerNorm weight and bias must be contiguous (H,) with H = ", H);
  TORCH_CHECK(H >= 1 && H <= kMaxHidden, "hidden size ", H, " is outside [1, ", kMaxHidden, "]");
}

}  // namespace

// §2 relu_layer_norm: LayerNorm(ReLU(x + node_shift)) over the features of x (H, V, B).
namespace {

void check_node_input(const at::Tensor& x, const at::Tensor& shift) {
  TORCH_CHECK(x.dim() == 3 && x.is_contiguous(), "relu_layer_norm: x must be contiguous (H, V, B)");
  TORCH_CHECK(!shift.defined() || shift.numel() == 0 ||
                  (shift.dim() == 2 && shift.size(0) == x.size(0) && shift.size(1) == x.size(1) && shift.is_contiguous()),
              "relu_layer_norm: node_shift must be empty or contiguous (H, V)");
}

template <typename scalar_t>
Pre<scalar_t> node_pre(const scalar_t* x, const scalar_t* shift, int64_t V, int64_t B, int64_t v, int64_t start) {
  return {x + v * B + start, V * B, nullptr, 0, shift ? shift + v : nullptr, V};
}

}  // namespace

at::Tensor relu_layer_norm_forward(const at::Tensor& x, const at::Tensor& node_shift, const at::Tensor& weight,
                                   const at::Tensor& bias, double eps) {
  check_node_input(x, node_shift);
  const int64_t H = x.size(0), V = x.size(1), B = x.size(2);
  check_norm(weight, bias, H);
  auto out = at::empty_like(x);
  const bool shifted = node_shift.defined() && node_shift.numel() > 0;
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "relu_layer_norm_forward", [&] {
    const scalar_t* in = x.data_ptr<scalar_t>();
    const scalar_t* shift = shifted ? node_shift.data_ptr<scalar_t>() : nullptr;
    const scalar_t* w = weight.data_ptr<scalar_t>();
    const scalar_t* beta = bias.data_ptr<scalar_t>();
    scalar_t* o = out.data_ptr<scalar_t>();
    at::parallel_for(0, V, 1, [&](int64_t v_begin, int64_t v_end) {
      scalar_t xhat[kMaxHidden][kLanes], active[kMaxHidden][kLanes], rstd[kLanes];
      for (int64_t v = v_begin; v < v_end; ++v) {
        for (int64_t start = 0; start < B; start += kLanes) {
          const int64_t lanes = std::min(kLanes, B - start);
          const Pre<scalar_t> pre = node_pre(in, shift, V, B, v, start);
          with_shape(H, lanes, [&](auto kH, auto kL) {
            normalise_tile<scalar_t, kH(), kL()>(pre, H, lanes, eps, xhat, active, rstd);
            affine_tile<scalar_t, kH(), kL(), false>(xhat, w, beta, H, lanes, o + v * B + start, V * B);
          });
        }
      }
    });
  });
  return out;
}

// Returns (d x (H, V, B), d node_shift (H, V) or empty, d weight (H), d bias (H)).
std::vector<at::Tensor> relu_layer_norm_backward(const at::Tensor& grad_out, const at::Tensor& x,
                                                 const at::Tensor& node_shift, const at::Tensor& weight,
                                                 const at::Tensor& bias, double eps) {
  check_node_input(x, node_shift);
  const int64_t H = x.size(0), V = x.size(1), B = x.size(2);
  check_norm(weight, bias, H);
  auto grad = grad_out.contiguous();
  const bool shifted = node_shift.defined() && node_shift.numel() > 0;
  auto d_x = at::empty_like(x);
  auto d_shift = shifted ? at::empty_like(node_shift) : at::empty({0}, x.options());
  auto d_weight_partial = at::empty({V, H, kLanes}, x.options());  // one partial per node, reduced in order
  auto d_bias_partial = at::empty({V, H, kLanes}, x.options());
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "relu_layer_norm_backward", [&] {
    const scalar_t* g = grad.data_ptr<scalar_t>();
    const scalar_t* in = x.data_ptr<scalar_t>();
    const scalar_t* shift = shifted ? node_shift.data_ptr<scalar_t>() : nullptr;
    const scalar_t* w = weight.data_ptr<scalar_t>();
    scalar_t* dx = d_x.data_ptr<scalar_t>();
    scalar_t* ds = shifted ? d_shift.data_ptr<scalar_t>() : nullptr;
    scalar_t* dw_all = d_weight_partial.data_ptr<scalar_t>();
    scalar_t* db_all = d_bias_partial.data_ptr<scalar_t>();
    at::parallel_for(0, V, 1, [&](int64_t v_begin, int64_t v_end) {
      scalar_t d_pre[kMaxHidden][kLanes];
      for (int64_t v = v_begin; v < v_end; ++v) {
        scalar_t d_weight[kMaxHidden][kLanes] = {}, d_bias[kMaxHidden][kLanes] = {}, d_node[kMaxHidden][kLanes] = {};
        for (int64_t start = 0; start < B; start += kLanes) {
          const int64_t lanes = std::min(kLanes, B - start);
          const Pre<scalar_t> pre = node_pre(in, shift, V, B, v, start);
          with_shape(H, lanes, [&](auto kH, auto kL) {
            backward_tile<scalar_t, kH(), kL()>(pre, g + v * B + start, V * B, w, H, lanes, eps, d_pre, d_weight,
                                                d_bias);
            store_tile<scalar_t, kH(), kL()>(d_pre, H, lanes, dx + v * B + start, V * B);
            add_tile<scalar_t, kH(), kL()>(d_pre, H, lanes, &d_node[0][0], kLanes);
          });
        }
        if (ds) {
          for (int64_t k = 0; k < H; ++k) {
            scalar_t total = 0;
            for (int64_t j = 0; j < kLanes; ++j) total += d_node[k][j];
            ds[k * V + v] = total;
          }
        }
        store_tile<scalar_t, 0, kLanes>(d_weight, H, kLanes, dw_all + v * H * kLanes, kLanes);
        store_tile<scalar_t, 0, kLanes>(d_bias, H, kLanes, db_all + v * H * kLanes, kLanes);
      }
    });
  });
  return {d_x, d_shift, reduce_partials(d_weight_partial), reduce_partials(d_bias_partial)};
}

// §3 node_update: Φ with its residual, for every node of every graph:
//      out = h + U2 · LayerNorm(ReLU(M · s + shift)) + u2
//    with s (H, V, B) the summed messages, M = U1·W (Φ's first layer after Ψ's last), shift (H, V)
//    the folded biases. Replaces two products, the fused ReLU → LayerNorm and two adds, forward
//    and backward, by one pass over the nodes; the backward recomputes y instead of storing it.
namespace {

constexpr int64_t kNodeChunks = 4;  // fixed node chunks: weight-gradient partials do not depend on threads

// out[k][j] = Σ_m weight[k·H + m] · in[m][j] (+ add[k]).
template <typename scalar_t, int64_t kH, int64_t kL>
inline void matvec_tile(const scalar_t* weight, const scalar_t (*in)[kLanes], scalar_t (*out)[kLanes],
                        int64_t dynamic_H, int64_t lanes) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    scalar_t acc[kLanes] = {};
    for (int64_t m = 0; m < H; ++m) {
      const scalar_t wkm = weight[k * H + m];
#pragma omp simd
      for (int64_t j = 0; j < L; ++j) acc[j] += wkm * in[m][j];
    }
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) out[k][j] = acc[j];
  }
}

// out[m][j] = Σ_k weight[k·H + m] · in[k][j]: the transposed product.
template <typename scalar_t, int64_t kH, int64_t kL>
inline void matvec_transposed_tile(const scalar_t* weight, const scalar_t (*in)[kLanes], scalar_t (*out)[kLanes],
                                   int64_t dynamic_H, int64_t lanes) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t m = 0; m < H; ++m) std::fill(out[m], out[m] + kLanes, scalar_t(0));
  for (int64_t k = 0; k < H; ++k) {
    for (int64_t m = 0; m < H; ++m) {
      const scalar_t wkm = weight[k * H + m];
#pragma omp simd
      for (int64_t j = 0; j < L; ++j) out[m][j] += wkm * in[k][j];
    }
  }
}

// acc[k][m][j] += a[k][j] · b[m][j]: per-lane outer products, reduced over lanes later.
template <typename scalar_t, int64_t kH, int64_t kL>
inline void outer_tile(const scalar_t (*a)[kLanes], const scalar_t (*b)[kLanes], scalar_t* acc, int64_t dynamic_H,
                       int64_t lanes) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    for (int64_t m = 0; m < H; ++m) {
      scalar_t* row = acc + (k * H + m) * kLanes;
#pragma omp simd
      for (int64_t j = 0; j < L; ++j) row[j] += a[k][j] * b[m][j];
    }
  }
}

template <typename scalar_t, int64_t kH, int64_t kL>
inline void load_tile(const scalar_t* from, int64_t stride, int64_t dynamic_H, int64_t lanes,
                      scalar_t (*tile)[kLanes]) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    const scalar_t* row = from + k * stride;
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) tile[k][j] = row[j];
  }
}

// pre = M·s + shift, then xhat, active, rstd of ReLU(pre) and y = LayerNorm(...) for one tile.
template <typename scalar_t, int64_t kH, int64_t kL>
inline void update_hidden_tile(const scalar_t (*s_tile)[kLanes], const scalar_t* M, const scalar_t* shift,
                               int64_t stride_shift, const scalar_t* ln_w, const scalar_t* ln_b, int64_t H,
                               int64_t lanes, double eps, scalar_t (*xhat)[kLanes], scalar_t (*active)[kLanes],
                               scalar_t* rstd, scalar_t (*y)[kLanes]) {
  scalar_t pre[kMaxHidden][kLanes];
  matvec_tile<scalar_t, kH, kL>(M, s_tile, pre, H, lanes);
  const Pre<scalar_t> in{&pre[0][0], kLanes, nullptr, 0, shift, stride_shift};
  normalise_tile<scalar_t, kH, kL>(in, H, lanes, eps, xhat, active, rstd);
  for (int64_t k = 0; k < H; ++k) std::fill(y[k], y[k] + kLanes, scalar_t(0));
  affine_tile<scalar_t, kH, kL, true>(xhat, ln_w, ln_b, H, lanes, &y[0][0], kLanes);
}

// out[k][j] = h[k][j] + (delta[k][j] + bias[k]) for one tile (feature stride `stride`).
template <typename scalar_t, int64_t kH, int64_t kL>
inline void residual_tile(const scalar_t* h, const scalar_t (*delta)[kLanes], const scalar_t* bias, int64_t dynamic_H,
                          int64_t lanes, int64_t stride, scalar_t* out) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    const scalar_t* hk = h + k * stride;
    scalar_t* ok = out + k * stride;
    const scalar_t b = bias[k];
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) ok[j] = hk[j] + (delta[k][j] + b);
  }
}

// rows[k][j] += from[k·stride + j]
template <typename scalar_t, int64_t kH, int64_t kL>
inline void add_rows(const scalar_t* from, int64_t stride, int64_t dynamic_H, int64_t lanes, scalar_t (*rows)[kLanes]) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    const scalar_t* f = from + k * stride;
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) rows[k][j] += f[j];
  }
}

// out[k·stride + j] = weight[k] · sum[k][j] + degree · bias[k]: LayerNorm's affine part, summed over edges.
template <typename scalar_t, int64_t kH, int64_t kL>
inline void scale_shift_store(const scalar_t (*sum)[kLanes], const scalar_t* weight, const scalar_t* bias,
                              scalar_t degree, int64_t dynamic_H, int64_t lanes, scalar_t* out, int64_t stride) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    scalar_t* o = out + k * stride;
    const scalar_t wk = weight[k], shift = degree * bias[k];
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) o[j] = wk * sum[k][j] + shift;
  }
}

// Per receiving node, from g = d out[:, v]: d normed = g ⊙ weight, its mean over features, and
// d bias += degree · g (every incoming edge adds g to it).
template <typename scalar_t, int64_t kH, int64_t kL>
inline void node_gradient_terms(const scalar_t* g, int64_t stride, const scalar_t* weight, scalar_t degree,
                                int64_t dynamic_H, int64_t lanes, scalar_t (*d_normed)[kLanes], scalar_t* mean_dn,
                                scalar_t (*d_bias)[kLanes]) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    const scalar_t* gk = g + k * stride;
    const scalar_t wk = weight[k];
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) {
      d_normed[k][j] = gk[j] * wk;
      mean_dn[j] += d_normed[k][j];
      d_bias[k][j] += degree * gk[j];
    }
  }
#pragma omp simd
  for (int64_t j = 0; j < L; ++j) mean_dn[j] /= scalar_t(H);
}

// One edge's d pre from its forward state and its receiver's d normed; adds xhat to xhat_sum.
template <typename scalar_t, int64_t kH, int64_t kL>
inline void edge_gradient(const scalar_t (*xhat)[kLanes], const scalar_t (*active)[kLanes], const scalar_t* rstd,
                          const scalar_t (*d_normed)[kLanes], const scalar_t* mean_dn, int64_t dynamic_H,
                          int64_t lanes, scalar_t (*d_pre)[kLanes], scalar_t (*xhat_sum)[kLanes]) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  scalar_t mean_dn_xhat[kLanes] = {};
  for (int64_t k = 0; k < H; ++k) {
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) {
      mean_dn_xhat[j] += d_normed[k][j] * xhat[k][j];
      xhat_sum[k][j] += xhat[k][j];
    }
  }
#pragma omp simd
  for (int64_t j = 0; j < L; ++j) mean_dn_xhat[j] /= scalar_t(H);
  for (int64_t k = 0; k < H; ++k) {
#pragma omp simd
    for (int64_t j = 0; j < L; ++j)
      d_pre[k][j] = active[k][j] * (rstd[j] * (d_normed[k][j] - mean_dn[j] - xhat[k][j] * mean_dn_xhat[j]));
  }
}

// d_weight[k][j] += g[k·stride + j] · sum[k][j]
template <typename scalar_t, int64_t kH, int64_t kL>
inline void accumulate_product(const scalar_t* g, int64_t stride, const scalar_t (*sum)[kLanes], int64_t dynamic_H,
                               int64_t lanes, scalar_t (*d_weight)[kLanes]) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  const int64_t L = kL > 0 ? kL : lanes;
  for (int64_t k = 0; k < H; ++k) {
    const scalar_t* gk = g + k * stride;
#pragma omp simd
    for (int64_t j = 0; j < L; ++j) d_weight[k][j] += gk[j] * sum[k][j];
  }
}

// Sums per-lane accumulators (rows, kLanes) into rows values, in lane order.
template <typename scalar_t>
inline void reduce_lanes(const scalar_t* acc, int64_t rows, scalar_t* into) {
  for (int64_t r = 0; r < rows; ++r) {
    scalar_t total = 0;
    for (int64_t j = 0; j < kLanes; ++j) total += acc[r * kLanes + j];
    into[r] = total;
  }
}

template <typename Body>
void for_each_node_chunk(int64_t V, const Body& body) {
  const int64_t size = (V + kNodeChunks - 1) / kNodeChunks;
  at::parallel_for(0, kNodeChunks, 1, [&](int64_t begin, int64_t end) {
    for (int64_t chunk = begin; chunk < end; ++chunk) body(chunk, chunk * size, std::min(V, (chunk + 1) * size));
  });
}

void check_update(const at::Tensor& h, const at::Tensor& s, const at::Tensor& shift, const at::Tensor& M,
                  const at::Tensor& U2, const at::Tensor& u2) {
  TORCH_CHECK(h.dim() == 3 && h.is_contiguous() && s.sizes() == h.sizes() && s.is_contiguous(),
              "node_update: h and s must be contiguous (H, V, B)");
  const int64_t H = h.size(0), V = h.size(1);
  TORCH_CHECK(shift.dim() == 2 && shift.size(0) == H && shift.size(1) == V && shift.is_contiguous(),
              "node_update: shift must be contiguous (H, V)");
  TORCH_CHECK(M.dim() == 2 && M.size(0) == H && M.size(1) == H && M.is_contiguous() && U2.sizes() == M.sizes() &&
                  U2.is_contiguous() && u2.dim() == 1 && u2.size(0) == H,
              "node_update: M and U2 must be contiguous (H, H), u2 (H,)");
}

}  // namespace

at::Tensor node_update_forward(const at::Tensor& h, const at::Tensor& s, const at::Tensor& shift, const at::Tensor& M,
                               const at::Tensor& U2, const at::Tensor& u2, const at::Tensor& ln_w,
                               const at::Tensor& ln_b, double eps) {
  check_update(h, s, shift, M, U2, u2);
  const int64_t H = h.size(0), V = h.size(1), B = h.size(2), plane = V * B;
  check_norm(ln_w, ln_b, H);
  auto out = at::empty_like(h);
  AT_DISPATCH_FLOATING_TYPES(h.scalar_type(), "node_update_forward", [&] {
    const scalar_t* hp = h.data_ptr<scalar_t>();
    const scalar_t* sp = s.data_ptr<scalar_t>();
    const scalar_t* shp = shift.data_ptr<scalar_t>();
    const scalar_t* Mp = M.data_ptr<scalar_t>();
    const scalar_t* U2p = U2.data_ptr<scalar_t>();
    const scalar_t* u2p = u2.data_ptr<scalar_t>();
    const scalar_t* wp = ln_w.data_ptr<scalar_t>();
    const scalar_t* bp = ln_b.data_ptr<scalar_t>();
    scalar_t* op = out.data_ptr<scalar_t>();
    for_each_node_chunk(V, [&](int64_t, int64_t v_begin, int64_t v_end) {
      scalar_t s_tile[kMaxHidden][kLanes], xhat[kMaxHidden][kLanes], active[kMaxHidden][kLanes], rstd[kLanes];
      scalar_t y[kMaxHidden][kLanes], delta[kMaxHidden][kLanes];
      for (int64_t v = v_begin; v < v_end; ++v) {
        for (int64_t start = 0; start < B; start += kLanes) {
          const int64_t lanes = std::min(kLanes, B - start), offset = v * B + start;
          with_shape(H, lanes, [&](auto kH, auto kL) {
            load_tile<scalar_t, kH(), kL()>(sp + offset, plane, H, lanes, s_tile);
            update_hidden_tile<scalar_t, kH(), kL()>(s_tile, Mp, shp + v, V, wp, bp, H, lanes, eps, xhat, active,
                                                     rstd, y);
            matvec_tile<scalar_t, kH(), kL()>(U2p, y, delta, H, lanes);
            residual_tile<scalar_t, kH(), kL()>(hp + offset, delta, u2p, H, lanes, plane, op + offset);
          });
        }
      }
    });
  });
  return out;
}

// Returns (d s (H, V, B), d shift (H, V), d M (H, H), d U2 (H, H), d u2 (H), d ln_w (H), d ln_b (H));
// d h is d out itself (the residual).
std::vector<at::Tensor> node_update_backward(const at::Tensor& grad_out, const at::Tensor& s, const at::Tensor& shift,
                                             const at::Tensor& M, const at::Tensor& U2, const at::Tensor& u2,
                                             const at::Tensor& ln_w, const at::Tensor& ln_b, double eps) {
  check_update(s, s, shift, M, U2, u2);
  const int64_t H = s.size(0), V = s.size(1), B = s.size(2), plane = V * B;
  check_norm(ln_w, ln_b, H);
  auto grad = grad_out.contiguous();
  auto d_s = at::empty_like(s);
  auto d_shift = at::empty_like(shift);
  auto d_M = at::empty({kNodeChunks, H, H}, s.options());  // per node chunk, summed below in order
  auto d_U2 = at::empty({kNodeChunks, H, H}, s.options());
  auto d_vectors = at::empty({kNodeChunks, 3, H}, s.options());  // d u2, d ln_w, d ln_b
  AT_DISPATCH_FLOATING_TYPES(s.scalar_type(), "node_update_backward", [&] {
    const scalar_t* gp = grad.data_ptr<scalar_t>();
    const scalar_t* sp = s.data_ptr<scalar_t>();
    const scalar_t* shp = shift.data_ptr<scalar_t>();
    const scalar_t* Mp = M.data_ptr<scalar_t>();
    const scalar_t* U2p = U2.data_ptr<scalar_t>();
    const scalar_t* wp = ln_w.data_ptr<scalar_t>();
    const scalar_t* bp = ln_b.data_ptr<scalar_t>();
    scalar_t* dsp = d_s.data_ptr<scalar_t>();
    scalar_t* dshp = d_shift.data_ptr<scalar_t>();
    for_each_node_chunk(V, [&](int64_t chunk, int64_t v_begin, int64_t v_end) {
      std::vector<scalar_t> acc_M(H * H * kLanes, 0), acc_U2(H * H * kLanes, 0);
      scalar_t acc_u2[kMaxHidden][kLanes] = {}, acc_w[kMaxHidden][kLanes] = {}, acc_b[kMaxHidden][kLanes] = {};
      scalar_t s_tile[kMaxHidden][kLanes], g_tile[kMaxHidden][kLanes], xhat[kMaxHidden][kLanes];
      scalar_t active[kMaxHidden][kLanes], rstd[kLanes], y[kMaxHidden][kLanes], d_y[kMaxHidden][kLanes];
      scalar_t d_pre[kMaxHidden][kLanes], d_s_tile[kMaxHidden][kLanes];
      for (int64_t v = v_begin; v < v_end; ++v) {
        scalar_t d_shift_lanes[kMaxHidden][kLanes] = {};
        for (int64_t start = 0; start < B; start += kLanes) {
          const int64_t lanes = std::min(kLanes, B - start), offset = v * B + start;
          with_shape(H, lanes, [&](auto kH, auto kL) {
            load_tile<scalar_t, kH(), kL()>(sp + offset, plane, H, lanes, s_tile);
            load_tile<scalar_t, kH(), kL()>(gp + offset, plane, H, lanes, g_tile);
            update_hidden_tile<scalar_t, kH(), kL()>(s_tile, Mp, shp + v, V, wp, bp, H, lanes, eps, xhat, active,
                                                     rstd, y);
            add_tile<scalar_t, kH(), kL()>(g_tile, H, lanes, &acc_u2[0][0], kLanes);
            outer_tile<scalar_t, kH(), kL()>(g_tile, y, acc_U2.data(), H, lanes);
            matvec_transposed_tile<scalar_t, kH(), kL()>(U2p, g_tile, d_y, H, lanes);
            normalised_backward_tile<scalar_t, kH(), kL()>(xhat, active, rstd, &d_y[0][0], kLanes, wp, H, lanes,
                                                           d_pre, acc_w, acc_b);
            add_tile<scalar_t, kH(), kL()>(d_pre, H, lanes, &d_shift_lanes[0][0], kLanes);
            outer_tile<scalar_t, kH(), kL()>(d_pre, s_tile, acc_M.data(), H, lanes);
            matvec_transposed_tile<scalar_t, kH(), kL()>(Mp, d_pre, d_s_tile, H, lanes);
            store_tile<scalar_t, kH(), kL()>(d_s_tile, H, lanes, dsp + offset, plane);
          });
        }
        scalar_t lane_sums[kMaxHidden];
        reduce_lanes(&d_shift_lanes[0][0], H, lane_sums);
        for (int64_t k = 0; k < H; ++k) dshp[k * V + v] = lane_sums[k];
      }
      reduce_lanes(acc_M.data(), H * H, d_M.data_ptr<scalar_t>() + chunk * H * H);
      reduce_lanes(acc_U2.data(), H * H, d_U2.data_ptr<scalar_t>() + chunk * H * H);
      scalar_t* vectors = d_vectors.data_ptr<scalar_t>() + chunk * 3 * H;
      reduce_lanes(&acc_u2[0][0], H, vectors);
      reduce_lanes(&acc_w[0][0], H, vectors + H);
      reduce_lanes(&acc_b[0][0], H, vectors + 2 * H);
    });
  });
  auto vectors = sum_leading(d_vectors);
  return {d_s, d_shift, sum_leading(d_M), sum_leading(d_U2), vectors[0], vectors[1], vectors[2]};
}

// §4 edge_block: the message sum with the node projection folded in. From h (H, V, B) and
//      W = [W_i ; W_s] (2H, H), c (H, B):  out[:, i] = Σ_{e: target[e] = i} LayerNorm(ReLU(W_i h_i + c + W_s h_source[e]))
//    The projections are computed per tile into a scratch buffer (V × H × kLanes, cache-resident)
//    instead of as a (2H, V, B) tensor written and read back, and the backward returns d h and
//    d W directly (no (2H, V, B) gradient either).
namespace {

template <typename scalar_t>
using TileRows = scalar_t (*)[kLanes];

template <typename scalar_t>
TileRows<scalar_t> node_rows(std::vector<scalar_t>& scratch, int64_t v, int64_t H) {
  return reinterpret_cast<TileRows<scalar_t>>(scratch.data() + v * H * kLanes);
}

// receiver[k][j] = (W_i h_v)[k][j] + c[k, start + j]
template <typename scalar_t, int64_t kH, int64_t kL>
inline void project_receiver(const scalar_t (*h_tile)[kLanes], const scalar_t* W, const scalar_t* c, int64_t B,
                             int64_t dynamic_H, int64_t lanes, scalar_t (*receiver)[kLanes]) {
  const int64_t H = kH > 0 ? kH : dynamic_H;
  matvec_tile<scalar_t, kH, kL>(W, h_tile, receiver, H, lanes);
  add_rows<scalar_t, kH, kL>(c, B, H, lanes, receiver);
}

// What the forward and the backward of one block read: h (H, V, B), W = [W_i ; W_s] (2H, H),
// c (H, B), LayerNorm's weight and bias (H), the edges grouped by target and their sources.
template <typename scalar_t>
struct EdgeBlockInputs {
  const scalar_t* h;
  const scalar_t* W;
  const scalar_t* c;
  const scalar_t* weight;
  const scalar_t* bias;
  const IncomingEdges& incoming;
  const int64_t* src;
  int64_t H, V, B;
  double eps;
};

// Where the backward of one tile writes: d h and d c in place, and the tile's partial d W,
// d weight, d bias (reduced over tiles in a fixed order by the caller).
template <typename scalar_t>
struct EdgeBlockGradients {
  scalar_t* d_h;
  scalar_t* d_c;
  scalar_t* d_W_tile;
  scalar_t* d_weight_tile;
  scalar_t* d_bias_tile;
};

template <typename scalar_t, int64_t kH, int64_t kL>
void edge_block_forward_tile(const EdgeBlockInputs<scalar_t>& in, int64_t start, int64_t lanes, scalar_t* out) {
  const int64_t H = kH > 0 ? kH : in.H;
  const int64_t V = in.V, B = in.B;
  const int64_t plane = V * B;
  const scalar_t *hp = in.h, *W = in.W, *c = in.c, *w = in.weight, *beta = in.bias;
  const IncomingEdges& incoming = in.incoming;
  const int64_t* src = in.src;
  const double eps = in.eps;
  std::vector<scalar_t> senders(V * H * kLanes);
  scalar_t h_tile[kMaxHidden][kLanes], receiver[kMaxHidden][kLanes], xhat[kMaxHidden][kLanes];
  scalar_t active[kMaxHidden][kLanes], rstd[kLanes], xhat_sum[kMaxHidden][kLanes];
  for (int64_t v = 0; v < V; ++v) {
    load_tile<scalar_t, kH, kL>(hp + v * B + start, plane, H, lanes, h_tile);
    matvec_tile<scalar_t, kH, kL>(W + H * H, h_tile, node_rows(senders, v, H), H, lanes);
  }
  for (int64_t v = 0; v < V; ++v) {
    load_tile<scalar_t, kH, kL>(hp + v * B + start, plane, H, lanes, h_tile);
    project_receiver<scalar_t, kH, kL>(h_tile, W, c + start, B, H, lanes, receiver);
    for (int64_t k = 0; k < H; ++k) std::fill(xhat_sum[k], xhat_sum[k] + kLanes, scalar_t(0));
    for (int64_t n = incoming.offsets[v]; n < incoming.offsets[v + 1]; ++n) {
      const Pre<scalar_t> pre{&receiver[0][0], kLanes, &node_rows(senders, src[incoming.order[n]], H)[0][0], kLanes,
                              nullptr, 0};
      normalise_tile<scalar_t, kH, kL>(pre, H, lanes, eps, xhat, active, rstd);
      add_tile<scalar_t, kH, kL>(xhat, H, lanes, &xhat_sum[0][0], kLanes);
    }
    const scalar_t degree = scalar_t(incoming.offsets[v + 1] - incoming.offsets[v]);
    scale_shift_store<scalar_t, kH, kL>(xhat_sum, w, beta, degree, H, lanes, out + v * B + start, plane);
  }
}

template <typename scalar_t, int64_t kH, int64_t kL>
void edge_block_backward_tile(const scalar_t* g, const EdgeBlockInputs<scalar_t>& in, int64_t start, int64_t lanes,
                              const EdgeBlockGradients<scalar_t>& out) {
  const int64_t H = kH > 0 ? kH : in.H;
  const int64_t V = in.V, B = in.B;
  const int64_t plane = V * B;
  const scalar_t *hp = in.h, *W = in.W, *c = in.c, *w = in.weight;
  const IncomingEdges& incoming = in.incoming;
  const int64_t* src = in.src;
  const double eps = in.eps;
  scalar_t *d_h = out.d_h, *d_c = out.d_c, *d_W_tile = out.d_W_tile, *d_w_tile = out.d_weight_tile;
  scalar_t* d_b_tile = out.d_bias_tile;
  std::vector<scalar_t> senders(V * H * kLanes), d_senders(V * H * kLanes, 0), d_receivers(V * H * kLanes);
  std::vector<scalar_t> acc_W(2 * H * H * kLanes, 0);  // per-lane d W, rows [W_i ; W_s]
  scalar_t h_tile[kMaxHidden][kLanes], receiver[kMaxHidden][kLanes], xhat[kMaxHidden][kLanes];
  scalar_t active[kMaxHidden][kLanes], rstd[kLanes], xhat_sum[kMaxHidden][kLanes], d_normed[kMaxHidden][kLanes];
  scalar_t d_pre[kMaxHidden][kLanes], d_back[kMaxHidden][kLanes];
  scalar_t d_context[kMaxHidden][kLanes] = {}, d_weight[kMaxHidden][kLanes] = {}, d_bias[kMaxHidden][kLanes] = {};
  for (int64_t v = 0; v < V; ++v) {
    load_tile<scalar_t, kH, kL>(hp + v * B + start, plane, H, lanes, h_tile);
    matvec_tile<scalar_t, kH, kL>(W + H * H, h_tile, node_rows(senders, v, H), H, lanes);
  }
  for (int64_t v = 0; v < V; ++v) {
    const int64_t first = incoming.offsets[v], last = incoming.offsets[v + 1];
    const scalar_t* gv = g + v * B + start;
    load_tile<scalar_t, kH, kL>(hp + v * B + start, plane, H, lanes, h_tile);
    project_receiver<scalar_t, kH, kL>(h_tile, W, c + start, B, H, lanes, receiver);
    scalar_t mean_dn[kLanes] = {};
    node_gradient_terms<scalar_t, kH, kL>(gv, plane, w, scalar_t(last - first), H, lanes, d_normed, mean_dn, d_bias);
    TileRows<scalar_t> d_receiver = node_rows(d_receivers, v, H);
    for (int64_t k = 0; k < H; ++k) {
      std::fill(xhat_sum[k], xhat_sum[k] + kLanes, scalar_t(0));
      std::fill(d_receiver[k], d_receiver[k] + kLanes, scalar_t(0));
    }
    for (int64_t n = first; n < last; ++n) {
      const int64_t sender = src[incoming.order[n]];
      const Pre<scalar_t> pre{&receiver[0][0], kLanes, &node_rows(senders, sender, H)[0][0], kLanes, nullptr, 0};
      normalise_tile<scalar_t, kH, kL>(pre, H, lanes, eps, xhat, active, rstd);
      edge_gradient<scalar_t, kH, kL>(xhat, active, rstd, d_normed, mean_dn, H, lanes, d_pre, xhat_sum);
      add_tile<scalar_t, kH, kL>(d_pre, H, lanes, &d_receiver[0][0], kLanes);
      add_tile<scalar_t, kH, kL>(d_pre, H, lanes, &node_rows(d_senders, sender, H)[0][0], kLanes);
    }
    accumulate_product<scalar_t, kH, kL>(gv, plane, xhat_sum, H, lanes, d_weight);
    add_tile<scalar_t, kH, kL>(d_receiver, H, lanes, &d_context[0][0], kLanes);
  }
  for (int64_t v = 0; v < V; ++v) {  // d h = W_iᵀ d receiver + W_sᵀ d sender; d W = Σ d (·) ⊗ h
    load_tile<scalar_t, kH, kL>(hp + v * B + start, plane, H, lanes, h_tile);
    TileRows<scalar_t> d_receiver = node_rows(d_receivers, v, H), d_sender = node_rows(d_senders, v, H);
    matvec_transposed_tile<scalar_t, kH, kL>(W, d_receiver, d_back, H, lanes);
    matvec_transposed_tile<scalar_t, kH, kL>(W + H * H, d_sender, d_pre, H, lanes);
    add_tile<scalar_t, kH, kL>(d_pre, H, lanes, &d_back[0][0], kLanes);
    store_tile<scalar_t, kH, kL>(d_back, H, lanes, d_h + v * B + start, plane);
    outer_tile<scalar_t, kH, kL>(d_receiver, h_tile, acc_W.data(), H, lanes);
    outer_tile<scalar_t, kH, kL>(d_sender, h_tile, acc_W.data() + H * H * kLanes, H, lanes);
  }
  reduce_lanes(acc_W.data(), 2 * H * H, d_W_tile);
  store_tile<scalar_t, kH, kL>(d_context, H, lanes, d_c + start, B);
  store_tile<scalar_t, 0, kLanes>(d_weight, H, kLanes, d_w_tile, kLanes);
  store_tile<scalar_t, 0, kLanes>(d_bias, H, kLanes, d_b_tile, kLanes);
}

void check_block(const at::Tensor& h, const at::Tensor& W, const at::Tensor& c, const at::Tensor& source,
                 const at::Tensor& target) {
  TORCH_CHECK(h.dim() == 3 && h.is_contiguous(), "edge_block: h must be contiguous (H, V, B)");
  const int64_t H = h.size(0);
  TORCH_CHECK(W.dim() == 2 && W.size(0) == 2 * H && W.size(1) == H && W.is_contiguous(),
              "edge_block: W must be contiguous (2H, H)");
  TORCH_CHECK(c.dim() == 2 && c.size(0) == H && c.size(1) == h.size(2) && c.is_contiguous(),
              "edge_block: context must be contiguous (H, B)");
  TORCH_CHECK(source.scalar_type() == at::kLong && target.scalar_type() == at::kLong && source.dim() == 1 &&
                  source.sizes() == target.sizes() && source.is_contiguous() && target.is_contiguous(),
              "edge_block: source and target must be contiguous int64 (E,)");
  const int64_t V = h.size(1);
  const int64_t* src = source.data_ptr<int64_t>();
  const int64_t* dst = target.data_ptr<int64_t>();
  for (int64_t e = 0; e < source.numel(); ++e) {
    TORCH_CHECK(src[e] >= 0 && src[e] < V && dst[e] >= 0 && dst[e] < V, "edge_block: edge ", e,
                " has a node index outside [0, ", V, ")");
  }
}

}  // namespace

at::Tensor edge_block_forward(const at::Tensor& h, const at::Tensor& W, const at::Tensor& c, const at::Tensor& weight,
                              const at::Tensor& bias, const at::Tensor& source, const at::Tensor& target, double eps) {
  check_block(h, W, c, source, target);
  const int64_t H = h.size(0), V = h.size(1), B = h.size(2), E = source.size(0);
  check_norm(weight, bias, H);
  auto out = at::empty_like(h);
  const IncomingEdges incoming = group_by_target(target.data_ptr<int64_t>(), E, V);
  const int64_t* src = source.data_ptr<int64_t>();
  AT_DISPATCH_FLOATING_TYPES(h.scalar_type(), "edge_block_forward", [&] {
    const EdgeBlockInputs<scalar_t> in{h.data_ptr<scalar_t>(), W.data_ptr<scalar_t>(), c.data_ptr<scalar_t>(),
                                       weight.data_ptr<scalar_t>(), bias.data_ptr<scalar_t>(), incoming, src, H, V, B,
                                       eps};
    scalar_t* o = out.data_ptr<scalar_t>();
    for_each_tile(B, [&](int64_t, int64_t start, int64_t lanes) {
      with_shape(H, lanes, [&](auto kH, auto kL) { edge_block_forward_tile<scalar_t, kH(), kL()>(in, start, lanes, o); });
    });
  });
  return out;
}

// Returns (d h (H, V, B), d W (2H, H), d context (H, B), d weight (H), d bias (H)).
std::vector<at::Tensor> edge_block_backward(const at::Tensor& grad_out, const at::Tensor& h, const at::Tensor& W,
                                            const at::Tensor& c, const at::Tensor& weight, const at::Tensor& bias,
                                            const at::Tensor& source, const at::Tensor& target, double eps) {
  check_block(h, W, c, source, target);
  const int64_t H = h.size(0), V = h.size(1), B = h.size(2), E = source.size(0);
  check_norm(weight, bias, H);
  auto grad = grad_out.contiguous();
  auto d_h = at::empty_like(h);
  auto d_c = at::empty_like(c);
  const int64_t tiles = (B + kLanes - 1) / kLanes;
  auto d_W_partial = at::empty({tiles, 2 * H, H}, h.options());
  auto d_weight_partial = at::empty({tiles, H, kLanes}, h.options());
  auto d_bias_partial = at::empty({tiles, H, kLanes}, h.options());
  const IncomingEdges incoming = group_by_target(target.data_ptr<int64_t>(), E, V);
  const int64_t* src = source.data_ptr<int64_t>();
  AT_DISPATCH_FLOATING_TYPES(h.scalar_type(), "edge_block_backward", [&] {
    const scalar_t* g = grad.data_ptr<scalar_t>();
    const EdgeBlockInputs<scalar_t> in{h.data_ptr<scalar_t>(), W.data_ptr<scalar_t>(), c.data_ptr<scalar_t>(),
                                       weight.data_ptr<scalar_t>(), bias.data_ptr<scalar_t>(), incoming, src, H, V, B,
                                       eps};
    scalar_t* dWp = d_W_partial.data_ptr<scalar_t>();
    scalar_t* dwp = d_weight_partial.data_ptr<scalar_t>();
    scalar_t* dbp = d_bias_partial.data_ptr<scalar_t>();
    for_each_tile(B, [&](int64_t tile, int64_t start, int64_t lanes) {
      const EdgeBlockGradients<scalar_t> out{d_h.data_ptr<scalar_t>(), d_c.data_ptr<scalar_t>(),
                                             dWp + tile * 2 * H * H, dwp + tile * H * kLanes, dbp + tile * H * kLanes};
      with_shape(H, lanes, [&](auto kH, auto kL) { edge_block_backward_tile<scalar_t, kH(), kL()>(g, in, start, lanes, out); });
    });
  });
  auto d_W = sum_leading(d_W_partial);
  return {d_h, d_W, d_c, reduce_partials(d_weight_partial), reduce_partials(d_bias_partial)};
}

// §5 Entry points message_block and update_block, whole blocks: the small per-block products
//    that feed the kernels (W_c·c + b_i, [W_i ; W_s], U1·W, deg·U1·b + u1) are formed here, and
//    their gradients returned per parameter, so one autograd node per block half replaces a dozen
//    small PyTorch ops. These products are
//    16 × 16 × 32 at most: plain loops beat a BLAS call's overhead, and their order is fixed.
namespace {

// op(a) · op(b) (+ bias broadcast over columns) for small contiguous matrices; op = transpose if asked.
at::Tensor small_mm(const at::Tensor& a, bool transpose_a, const at::Tensor& b, bool transpose_b,
                    const at::Tensor& column_bias = at::Tensor()) {
  const int64_t n = transpose_a ? a.size(1) : a.size(0), k = transpose_a ? a.size(0) : a.size(1);
  const int64_t m = transpose_b ? b.size(0) : b.size(1);
  TORCH_CHECK((transpose_b ? b.size(1) : b.size(0)) == k, "small_mm: inner sizes differ");
  auto a_c = a.contiguous(), b_c = b.contiguous();
  auto out = at::empty({n, m}, a.options());
  AT_DISPATCH_FLOATING_TYPES(a.scalar_type(), "small_mm", [&] {
    const scalar_t* A = a_c.data_ptr<scalar_t>();
    const scalar_t* Bm = b_c.data_ptr<scalar_t>();
    const scalar_t* bias = column_bias.defined() ? column_bias.data_ptr<scalar_t>() : nullptr;
    scalar_t* O = out.data_ptr<scalar_t>();
    const int64_t lda = a.size(1), ldb = b.size(1);
    for (int64_t i = 0; i < n; ++i) {
      for (int64_t j = 0; j < m; ++j) {
        scalar_t total = bias ? bias[i] : scalar_t(0);
        for (int64_t p = 0; p < k; ++p) {
          const scalar_t x = transpose_a ? A[p * lda + i] : A[i * lda + p];
          const scalar_t y = transpose_b ? Bm[j * ldb + p] : Bm[p * ldb + j];
          total += x * y;
        }
        O[i * m + j] = total;
      }
    }
  });
  return out;
}

at::Tensor column(const at::Tensor& v) { return v.reshape({-1, 1}); }
at::Tensor row(const at::Tensor& v) { return v.reshape({1, -1}); }

}  // namespace

at::Tensor message_block_forward(const at::Tensor& h, const at::Tensor& W_i, const at::Tensor& W_s,
                                 const at::Tensor& b_i, const at::Tensor& W_c, const at::Tensor& c,
                                 const at::Tensor& ln_w, const at::Tensor& ln_b, const at::Tensor& source,
                                 const at::Tensor& target, double eps) {
  const auto per_graph = small_mm(W_c, false, c, false, b_i);  // (H, B) = W_c·c + b_i
  return edge_block_forward(h, at::cat({W_i, W_s}), per_graph, ln_w, ln_b, source, target, eps);
}

// Returns (d h, d W_i, d W_s, d b_i, d W_c, d c, d ln_w, d ln_b).
std::vector<at::Tensor> message_block_backward(const at::Tensor& grad_out, const at::Tensor& h, const at::Tensor& W_i,
                                               const at::Tensor& W_s, const at::Tensor& b_i, const at::Tensor& W_c,
                                               const at::Tensor& c, const at::Tensor& ln_w, const at::Tensor& ln_b,
                                               const at::Tensor& source, const at::Tensor& target, double eps) {
  const int64_t H = h.size(0);
  const auto per_graph = small_mm(W_c, false, c, false, b_i);
  auto grads = edge_block_backward(grad_out, h, at::cat({W_i, W_s}), per_graph, ln_w, ln_b, source, target, eps);
  const at::Tensor& d_per_graph = grads[2];  // (H, B)
  const auto ones = at::ones({d_per_graph.size(1), 1}, d_per_graph.options());
  return {grads[0],
          grads[1].narrow(0, 0, H).contiguous(),
          grads[1].narrow(0, H, H).contiguous(),
          small_mm(d_per_graph, false, ones, false).reshape({H}),
          small_mm(d_per_graph, false, c, true),
          small_mm(W_c, true, d_per_graph, false),
          grads[3],
          grads[4]};
}

at::Tensor update_block_forward(const at::Tensor& h, const at::Tensor& s, const at::Tensor& U1, const at::Tensor& W,
                                const at::Tensor& b, const at::Tensor& u1, const at::Tensor& degree,
                                const at::Tensor& U2, const at::Tensor& u2, const at::Tensor& ln_w,
                                const at::Tensor& ln_b, double eps) {
  const auto M = small_mm(U1, false, W, false);                                         // (H, H)
  const auto shift = small_mm(small_mm(U1, false, column(b), false), false, row(degree), false, u1);  // (H, V)
  return node_update_forward(h, s, shift, M, U2, u2, ln_w, ln_b, eps);
}

// Returns (d s, d U1, d W, d b, d u1, d U2, d u2, d ln_w, d ln_b); d h is d out (the residual).
std::vector<at::Tensor> update_block_backward(const at::Tensor& grad_out, const at::Tensor& s, const at::Tensor& U1,
                                              const at::Tensor& W, const at::Tensor& b, const at::Tensor& u1,
                                              const at::Tensor& degree, const at::Tensor& U2, const at::Tensor& u2,
                                              const at::Tensor& ln_w, const at::Tensor& ln_b, double eps) {
  const int64_t H = U1.size(0);
  const auto M = small_mm(U1, false, W, false);
  const auto shift = small_mm(small_mm(U1, false, column(b), false), false, row(degree), false, u1);
  auto grads = node_update_backward(grad_out, s, shift, M, U2, u2, ln_w, ln_b, eps);
  const at::Tensor &d_shift = grads[1], &d_M = grads[2];
  const auto q = small_mm(d_shift, false, column(degree), false);  // (H, 1): d (U1·b)
  const auto ones = at::ones({d_shift.size(1), 1}, d_shift.options());
  return {grads[0],
          small_mm(d_M, false, W, true).add_(small_mm(q, false, row(b), false)),
          small_mm(U1, true, d_M, false),
          small_mm(U1, true, q, false).reshape({H}),
          small_mm(d_shift, false, ones, false).reshape({H}),
          grads[3],
          grads[4],
          grads[5],
          grads[6]};
}

// §6 Entry point mlp: second(LayerNorm(ReLU(first(x)))) for the encoders and heads, x (I, V, B) → (O, V, B);
//    the products are BLAS calls, the ReLU → LayerNorm the fused kernel. One autograd node per MLP.
// Returns (out, pre, y): pre = first(x) and y = LayerNorm(ReLU(pre)) are kept for the backward.
std::vector<at::Tensor> mlp_forward(const at::Tensor& x, const at::Tensor& U1, const at::Tensor& b1,
                                    const at::Tensor& ln_w, const at::Tensor& ln_b, const at::Tensor& U2,
                                    const at::Tensor& b2, double eps) {
  TORCH_CHECK(x.dim() == 3 && x.size(0) == U1.size(1) && U2.size(1) == U1.size(0), "mlp: shapes do not chain");
  const int64_t H = U1.size(0), O = U2.size(0), V = x.size(1), B = x.size(2);
  const auto pre = at::mm(U1, x.reshape({x.size(0), -1})).view({H, V, B});
  const auto y = relu_layer_norm_forward(pre, b1.unsqueeze(1).expand({H, V}).contiguous(), ln_w, ln_b, eps);
  const auto out = at::addmm(b2.unsqueeze(1), U2, y.view({H, -1})).view({O, V, B});
  return {out, pre, y};
}

// Returns (d x (empty unless asked), d U1, d b1, d ln_w, d ln_b, d U2, d b2).
std::vector<at::Tensor> mlp_backward(const at::Tensor& grad_out, const at::Tensor& x, const at::Tensor& pre,
                                     const at::Tensor& y, const at::Tensor& U1, const at::Tensor& b1,
                                     const at::Tensor& ln_w, const at::Tensor& ln_b, const at::Tensor& U2,
                                     bool input_gradient, double eps) {
  const int64_t H = U1.size(0), V = x.size(1), B = x.size(2);
  const auto d_out = grad_out.contiguous().view({U2.size(0), -1});
  const auto d_y = at::mm(U2.t(), d_out).view({H, V, B});
  auto norm_grads = relu_layer_norm_backward(d_y, pre, b1.unsqueeze(1).expand({H, V}).contiguous(), ln_w, ln_b, eps);
  const auto d_pre = norm_grads[0].view({H, -1});
  return {input_gradient ? at::mm(U1.t(), d_pre).view(x.sizes()) : at::empty({0}, x.options()),
          at::mm(d_pre, x.reshape({x.size(0), -1}).t()),
          sum_leading(norm_grads[1].t().contiguous()),
          norm_grads[2],
          norm_grads[3],
          at::mm(d_out, y.view({H, -1}).t()),
          sum_leading(d_out.t().contiguous())};
}

// §7 The Python bindings (models/fused.py calls them).
PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("message_block_forward", &message_block_forward, "Ψ summed over incoming edges, from the block's parameters");
  m.def("message_block_backward", &message_block_backward, "its backward, per parameter");
  m.def("update_block_forward", &update_block_forward, "h + Φ(Σ Ψ), from the block's parameters");
  m.def("update_block_backward", &update_block_backward, "its backward, per parameter");
  m.def("mlp_forward", &mlp_forward, "second(LayerNorm(ReLU(first(x)))), feature-major (I, V, B) → (O, V, B)");
  m.def("mlp_backward", &mlp_backward, "its backward");
}
