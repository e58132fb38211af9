"""PyBullet-simulated textiles: the D_SIM data of paper §IV-A."""
