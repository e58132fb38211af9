"""The EC-GNN's per-node input layout, without torch: data/sim_graphs.py writes it for every node of an
episode and models/gnn.py's node encoder reads it, so reading episodes imports neither torch nor PyG
(log_models imports them only when it loads an EC-GNN; sim_to_real never imports PyG)."""

NODE_INPUT = 7  # position (3) + action (3) + grasped flag (1)
