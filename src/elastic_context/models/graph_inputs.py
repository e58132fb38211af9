"""The EC-GNN's per-node input layout, without torch: data/sim_graphs.py writes it for every node of an
episode and models/gnn.py's node encoder reads it, so a process that only builds or reads graphs
(logging models, planning pulls, a report) need not import the network's frameworks."""

NODE_INPUT = 7  # position (3) + action (3) + grasped flag (1)
