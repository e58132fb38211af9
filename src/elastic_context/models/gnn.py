"""The EC-conditioned graph network (paper §III-B): encode → T message-passing steps → decode.

h_i^τ = h_i^{τ−1} + Φ(Σ_{s∈N_i} Ψ(h_i^{τ−1}, h_s^{τ−1}, c))  (residual, as in MeshGraphNets)

Node input: position x^t (3) ‖ action a^t on grasped nodes (zeros elsewhere) ‖ grasped flag (1).
Edge input: the textile's context, `context_width` values, the same on every edge of a graph
(data/sim_graphs.context: the n EC values of an `ec<n>` variant, the stiffness k for the oracle,
a constant 1 for the baseline, i.e. no elastic information).
Outputs: per-node displacement (3) and the graph's force (per-node head, then mean pooling).

Two implementations with the same parameters:
- `forward`, what training and rollouts call, for B graphs that share one topology, with
  per-graph context: inputs are (B, V, F), and inside, tensors are feature-major (H, V, B). It
  decides once, in `ECGraphNet.forward`, whether the fused C++ kernels or their eager PyTorch
  algebra run (models/fused.uses_kernel). Every linear part of Ψ moves from
  edges to nodes: its first layer is split as W_i·h_i + W_s·h_s + W_c·c (W_c·c once per graph);
  its last layer is linear, so it is applied after the sum over neighbours
  (Σ_s (W z_is + b) = W Σ_s z_is + deg_i·b) and folded into Φ's first layer. Only ReLU and
  LayerNorm stay per edge. Each block runs as two fused C++ kernels (models/fused.py: the message
  sum, and the residual update), each encoder and head as one. Benchmark:
  benchmarks/gnn_throughput.py.
- `reference` on a PyG batch (`x` (N, F), `edge_index` (2, E), `edge_attr` (E, C), `batch` (N,)),
  built from `MessagePassing` layers: the paper's equations as written, which the equivalence
  tests hold `forward` to (tests/test_gnn.py).
"""

from __future__ import annotations

import torch
from torch import nn
from torch_geometric.nn import MessagePassing, global_mean_pool

from elastic_context.models.fused import feature_major_mlp, message_block, update_block, uses_kernel
from elastic_context.models.graph_inputs import NODE_INPUT
from elastic_context.models.mlp import ONE_HIDDEN_LAYER_NORMED, check_layer_order, mlp

MESSAGE_REST = (nn.ReLU, nn.LayerNorm, nn.Linear)  # Ψ after its split first layer


class ProcessorBlock(MessagePassing):
    """One propagation step; Ψ's first layer is split so both implementations share weights."""

    def __init__(self, hidden: int):
        super().__init__(aggr="add")
        self.first_i = nn.Linear(hidden, hidden)  # W_i (with the bias)
        self.first_s = nn.Linear(hidden, hidden, bias=False)  # W_s
        self.first_c = nn.Linear(hidden, hidden, bias=False)  # W_c
        self.message_rest = nn.Sequential(nn.ReLU(), nn.LayerNorm(hidden), nn.Linear(hidden, hidden))  # MESSAGE_REST
        self.update_mlp = mlp(hidden, (hidden,), hidden, layer_norm=True)  # Φ: no LayerNorm on its final layer

    def forward(self, h: torch.Tensor, source: torch.Tensor, target: torch.Tensor, c: torch.Tensor,
                degree: torch.Tensor, kernel: bool) -> torch.Tensor:
        # Feature-major: h (H, V, B); source, target: (E,); c: (H, B) encoded context per graph;
        # degree: (V,) incoming edges per node; kernel: run the fused kernels (else eager)
        _, norm, last = check_layer_order(self.message_rest, MESSAGE_REST)
        first_update, _, update_norm, second_update = check_layer_order(self.update_mlp, ONE_HIDDEN_LAYER_NORMED)
        summed = message_block(h, c, self.first_i, self.first_s, self.first_c, norm, source, target, kernel)  # (H, V, B)
        return update_block(h, summed, last, first_update, update_norm, second_update, degree, kernel)  # h + Φ(...)

    def reference(self, h: torch.Tensor, edge_index: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        # h: (N, H), edge_index: (2, E) [source s, target i], c: (E, H)
        aggregated = self.propagate(edge_index, h=h, c=c)  # (N, H)
        return h + self.update_mlp(aggregated)

    def message(self, h_i: torch.Tensor, h_j: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        # h_i: (E, H) target, h_j: (E, H) source, c: (E, H)
        return self.message_rest(self.first_i(h_i) + self.first_s(h_j) + self.first_c(c))


class ECGraphNet(nn.Module):
    """Encode–process–decode network over graphs with a per-graph context `context_width` wide."""

    def __init__(self, context_width: int, hidden: int = 16, steps: int = 8):
        super().__init__()
        self.context_width = context_width
        self.hidden = hidden
        self.node_encoder = mlp(NODE_INPUT, (hidden,), hidden, layer_norm=True)
        self.edge_encoder = mlp(context_width, (hidden,), hidden, layer_norm=True)
        self.blocks = nn.ModuleList(ProcessorBlock(hidden) for _ in range(steps))
        self.displacement_head = mlp(hidden, (hidden,), 3, layer_norm=True)
        self.force_head = mlp(hidden, (hidden,), 1, layer_norm=True)

    def uses_kernel(self, x: torch.Tensor) -> bool:
        """Whether inputs like `x` run through the fused kernels (models/fused.uses_kernel): the
        kernels' tiles must hold the widest layer, hidden or input."""
        return uses_kernel(x, max(self.hidden, NODE_INPUT, self.context_width))

    def forward(self, x, edge_index, context) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, V, 7), edge_index (2, E) shared by all graphs, context (B, C) → (B, V, 3), (B,)."""
        kernel = self.uses_kernel(x)
        source, target = edge_index
        degree = torch.bincount(target, minlength=x.shape[1]).to(x.dtype)  # (V,)
        h = feature_major_mlp(self.node_encoder, x.permute(2, 1, 0).contiguous(), kernel)  # (H, V, B)
        c = feature_major_mlp(self.edge_encoder, context.t().contiguous(), kernel)  # (H, B): one context per graph
        for block in self.blocks:
            h = block(h, source, target, c, degree, kernel)
        force = feature_major_mlp(self.force_head, h, kernel).mean(dim=1).squeeze(0)  # (B,)
        return feature_major_mlp(self.displacement_head, h, kernel).permute(2, 1, 0), force  # (B, V, 3), (B,)

    def reference(self, x, edge_index, edge_attr, batch) -> tuple[torch.Tensor, torch.Tensor]:
        """The PyG message-passing form of `forward`: x (N, 7), edge_index (2, E), edge_attr (E, C),
        batch (N,) → displacement (N, 3), force (G,)."""
        h = self.node_encoder(x)  # (N, H)
        c = self.edge_encoder(edge_attr)  # (E, H)
        for block in self.blocks:
            h = block.reference(h, edge_index, c)
        force = global_mean_pool(self.force_head(h), batch).squeeze(-1)  # (G,)
        return self.displacement_head(h), force
