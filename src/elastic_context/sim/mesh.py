"""The square cloth mesh: vertex layout, grasped nodes, 12×12 graph and its downsampling.

Vertices are row-major on an n×n grid in the cloth's (u, v) coordinates, u along x and v along y:
vertex (i, j) has index j·n + i and rest position (u_i, v_j, 0), u, v ∈ [−side/2, side/2].

A crimped cloth (crimp c > 0) has its rows at alternating heights: row j at (−1)^j·A, with A such
that a structural spring between two rows is h·(1 + c) long over the row spacing h. A stretch along
v first unfolds the zigzag, which only the bending springs (straight between rows j and j + 2)
resist, and from the strain c on it stretches the structural springs: the cloth stiffens, as a
knit does when its loops straighten before its yarn stretches.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def zigzag_amplitude(crimp: float, spacing: float) -> float:
    """A such that a spring between rows at ±A spans spacing·(1 + crimp) over the row spacing."""
    return 0.5 * spacing * math.sqrt((1.0 + crimp) ** 2 - 1.0)


def grid_vertices(n: int, side: float, crimp: float = 0.0) -> np.ndarray:
    """(n·n, 3) rest positions, row-major (index j·n + i); row j at height (−1)^j·A for a crimp."""
    coords = np.linspace(-side / 2, side / 2, n)
    u, v = np.meshgrid(coords, coords)  # (n, n) each, [j, i]
    heights = np.zeros(n * n)
    if crimp > 0:
        rows = np.arange(n * n) // n
        heights = np.where(rows % 2 == 0, 1.0, -1.0) * zigzag_amplitude(crimp, side / (n - 1))
    return np.column_stack([u.ravel(), v.ravel(), heights])


def stretch_strain(positions: np.ndarray, n: int, side: float) -> float:
    """The largest strain along v of any column of vertices, in the stretch's sense (Δlength/l0):
    its length through the midpoints of consecutive rows over their rest spacing, minus 1. The
    midpoints of a crimped cloth's zigzag lie on its centre plane, so the unfolding counts and the
    zigzag itself does not: 0 at rest, c once a crimp c is pulled straight."""
    grid = np.asarray(positions, dtype=float).reshape(n, n, 3)  # [j, i]
    midpoints = 0.5 * (grid[1:] + grid[:-1])
    lengths = np.linalg.norm(np.diff(midpoints, axis=0), axis=-1).sum(axis=0)  # per column i
    return float(lengths.max() / ((n - 2) * side / (n - 1)) - 1.0)


def write_obj(path: str | Path, n: int, side: float, crimp: float = 0.0) -> Path:
    """A triangulated n×n grid as Wavefront OBJ (what loadSoftBody reads)."""
    path = Path(path)
    lines = [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in grid_vertices(n, side, crimp)]
    for j in range(n - 1):
        for i in range(n - 1):
            a = j * n + i + 1  # OBJ indices are 1-based
            lines += [f"f {a} {a + 1} {a + n + 1}", f"f {a} {a + n + 1} {a + n}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def grasped_nodes(n: int, count: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Vertex indices grasped by the two grippers: the `count` middle nodes of the v = −side/2
    edge (gripper 0) and of the v = +side/2 edge (gripper 1). Fixed across textiles."""
    start = (n - count) // 2
    columns = np.arange(start, start + count)
    return columns + 0 * n, columns + (n - 1) * n


def downsample_weights(n_fine: int, n_coarse: int) -> np.ndarray:
    """(n_coarse², n_fine²) bilinear interpolation matrix in the mesh's (u, v) coordinates.

    Coarse node (a, b) sits at u = a/(n_coarse−1), v = b/(n_coarse−1) of the cloth; its position is
    the bilinear blend of the four fine vertices around that (u, v). Corners map exactly to corners.
    """
    weights = np.zeros((n_coarse * n_coarse, n_fine * n_fine))
    positions = np.linspace(0.0, n_fine - 1.0, n_coarse)
    for b, y in enumerate(positions):
        j0 = min(int(np.floor(y)), n_fine - 2)
        fy = y - j0
        for a, x in enumerate(positions):
            i0 = min(int(np.floor(x)), n_fine - 2)
            fx = x - i0
            row = b * n_coarse + a
            for dj, wy in ((0, 1 - fy), (1, fy)):
                for di, wx in ((0, 1 - fx), (1, fx)):
                    weights[row, (j0 + dj) * n_fine + i0 + di] += wx * wy
    return weights


def grid_edges(n: int) -> np.ndarray:
    """(2, E) directed edges of the n×n grid graph (4-neighbourhood, both directions)."""
    index = np.arange(n * n).reshape(n, n)  # [j, i]
    horizontal = np.stack([index[:, :-1].ravel(), index[:, 1:].ravel()])
    vertical = np.stack([index[:-1, :].ravel(), index[1:, :].ravel()])
    undirected = np.concatenate([horizontal, vertical], axis=1)
    return np.concatenate([undirected, undirected[::-1]], axis=1)


def coarse_grasped_nodes(n_fine: int, n_coarse: int, count: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Coarse nodes that carry the action: coarse nodes of the two grasped edges whose u lies within
    the grasped span of fine nodes."""
    fine0, _ = grasped_nodes(n_fine, count)
    u_low, u_high = fine0.min() / (n_fine - 1), fine0.max() / (n_fine - 1)
    u = np.linspace(0, 1, n_coarse)
    columns = np.flatnonzero((u >= u_low - 1e-9) & (u <= u_high + 1e-9))
    if columns.size == 0:  # a span narrower than the coarse spacing: take the nearest column
        columns = np.array([int(np.argmin(np.abs(u - (u_low + u_high) / 2)))])
    return columns, columns + (n_coarse - 1) * n_coarse
