"""The EC-conditioned graph network (paper §III-B): encode → T message-passing steps → decode.

h_i^τ = h_i^{τ−1} + Φ(Σ_{s∈N_i} Ψ(h_i^{τ−1}, h_s^{τ−1}, c))  (residual, as in MeshGraphNets)

Node input: position x^t (3) ‖ action a^t on grasped nodes (zeros elsewhere) ‖ grasped flag (1).
Edge input: the textile's context (n_ec values, the same on every edge of a graph); a model with
n_ec = 0 (the baseline) gets a constant 1 instead, i.e. no elastic information.
Outputs: per-node displacement (3) and the graph's force (per-node head, then mean pooling).

Two interchangeable implementations with the same parameters:
- `forward` on a PyG batch (`x` (N, F), `edge_index` (2, E), `edge_attr` (E, C), `batch` (N,)),
  built from `MessagePassing` layers — the reference;
- `forward_shared` for B graphs that share one topology, with per-graph context: inputs are
  (B, V, F), and inside, tensors are feature-major (H, V, B). Every linear part of Ψ moves from
  edges to nodes: its first layer is split as W_i·h_i + W_s·h_s + W_c·c (W_c·c once per graph);
  its last layer is linear, so it is applied after the sum over neighbours
  (Σ_s (W z_is + b) = W Σ_s z_is + deg_i·b) and folded into Φ's first layer. Only ReLU and
  LayerNorm stay per edge. Each block runs as two fused C++ kernels (models/fused.py: the message
  sum, and the residual update), each encoder and head as one. Benchmark:
  benchmarks/gnn_throughput.py.
"""

from __future__ import annotations

import torch
from torch import nn
from torch_geometric.nn import MessagePassing, global_mean_pool

from elastic_context.models.fused import feature_major_mlp, message_block, update_block
from elastic_context.models.mlp import ONE_HIDDEN_LAYER_NORMED, check_layer_order, mlp

NODE_INPUT = 7  # position (3) + action (3) + grasped flag (1)
MESSAGE_REST = (nn.ReLU, nn.LayerNorm, nn.Linear)  # Ψ after its split first layer


def edge_input_dim(n_ec: int) -> int:
    return max(n_ec, 1)


class ProcessorBlock(MessagePassing):
    """One propagation step; Ψ's first layer is split so both implementations share weights."""

    def __init__(self, hidden: int):
        super().__init__(aggr="add")
        self.first_i = nn.Linear(hidden, hidden)  # W_i (with the bias)
        self.first_s = nn.Linear(hidden, hidden, bias=False)  # W_s
        self.first_c = nn.Linear(hidden, hidden, bias=False)  # W_c
        self.message_rest = nn.Sequential(nn.ReLU(), nn.LayerNorm(hidden), nn.Linear(hidden, hidden))  # MESSAGE_REST
        self.update_mlp = mlp(hidden, (hidden,), hidden, layer_norm=True)  # Φ: no LayerNorm on its final layer

    def forward(self, h: torch.Tensor, edge_index: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        # h: (N, H), edge_index: (2, E) [source s, target i], c: (E, H)
        aggregated = self.propagate(edge_index, h=h, c=c)  # (N, H)
        return h + self.update_mlp(aggregated)

    def message(self, h_i: torch.Tensor, h_j: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        # h_i: (E, H) target, h_j: (E, H) source, c: (E, H)
        return self.message_rest(self.first_i(h_i) + self.first_s(h_j) + self.first_c(c))

    def forward_shared(self, h: torch.Tensor, source: torch.Tensor, target: torch.Tensor,
                       c: torch.Tensor, degree: torch.Tensor) -> torch.Tensor:
        # Feature-major: h (H, V, B); source, target: (E,); c: (H, B) encoded context per graph;
        # degree: (V,) incoming edges per node
        _, norm, last = check_layer_order(self.message_rest, MESSAGE_REST)
        first_update, _, update_norm, second_update = check_layer_order(self.update_mlp, ONE_HIDDEN_LAYER_NORMED)
        summed = message_block(h, c, self.first_i, self.first_s, self.first_c, norm, source, target)  # (H, V, B)
        return update_block(h, summed, last, first_update, update_norm, second_update, degree)  # h + Φ(...)


class ECGraphNet(nn.Module):
    """Encode–process–decode network; `n_ec = 0` is the baseline without elastic information."""

    def __init__(self, n_ec: int, hidden: int = 16, steps: int = 8):
        super().__init__()
        self.n_ec = n_ec
        self.hidden = hidden
        self.node_encoder = mlp(NODE_INPUT, (hidden,), hidden, layer_norm=True)
        self.edge_encoder = mlp(edge_input_dim(n_ec), (hidden,), hidden, layer_norm=True)
        self.blocks = nn.ModuleList(ProcessorBlock(hidden) for _ in range(steps))
        self.displacement_head = mlp(hidden, (hidden,), 3, layer_norm=True)
        self.force_head = mlp(hidden, (hidden,), 1, layer_norm=True)

    def forward(self, x, edge_index, edge_attr, batch) -> tuple[torch.Tensor, torch.Tensor]:
        """x (N, 7), edge_index (2, E), edge_attr (E, C), batch (N,) → displacement (N, 3), force (G,)."""
        h = self.node_encoder(x)  # (N, H)
        c = self.edge_encoder(edge_attr)  # (E, H)
        for block in self.blocks:
            h = block(h, edge_index, c)
        force = global_mean_pool(self.force_head(h), batch).squeeze(-1)  # (G,)
        return self.displacement_head(h), force

    def forward_shared(self, x, edge_index, context) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, V, 7), edge_index (2, E) shared by all graphs, context (B, C) → (B, V, 3), (B,)."""
        source, target = edge_index
        degree = torch.bincount(target, minlength=x.shape[1]).to(x.dtype)  # (V,)
        h = feature_major_mlp(self.node_encoder, x.permute(2, 1, 0).contiguous())  # (H, V, B)
        c = feature_major_mlp(self.edge_encoder, context.t().contiguous())  # (H, B): one context per graph
        for block in self.blocks:
            h = block.forward_shared(h, source, target, c, degree)
        force = feature_major_mlp(self.force_head, h).mean(dim=1).squeeze(0)  # (B,)
        return feature_major_mlp(self.displacement_head, h).permute(2, 1, 0), force  # (B, V, 3), (B,)
