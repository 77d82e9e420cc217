"""Matplotlib figures: configurations in 3-D (rods thick, cables thin)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files, not windows: figures are written for reports

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

from tensegrity_rs.structure import Structure  # noqa: E402

ROD_COLOR = "#8c2d04"
CABLE_COLOR = "#2171b5"


def draw_configuration(ax, structure: Structure, positions: ArrayLike, *, alpha: float = 1.0):
    """Draws one configuration on a 3-D axis: rods as thick lines, cables thin, nodes dots.

    Example:
        >>> import tensegrity_rs as tr
        >>> fig = plt.figure(); ax = fig.add_subplot(projection="3d")
        >>> s = tr.six_bar(); _ = draw_configuration(ax, s, s.nominal_positions)
        >>> plt.close(fig)
    """
    x = np.asarray(positions, dtype=float).reshape(structure.num_nodes, 3)
    for (i, j), rod in zip(structure.members, structure.is_rod):
        seg = x[[i, j]]
        ax.plot(
            *seg.T,
            color=ROD_COLOR if rod else CABLE_COLOR,
            lw=4.0 if rod else 1.0,
            alpha=alpha,
            solid_capstyle="round",
        )
    ax.scatter(*x.T, color="k", s=8, alpha=alpha, depthshade=False)
    return ax


def set_equal_3d(ax, points: ArrayLike, margin: float = 0.1) -> None:
    """Equal scaling on all three axes around ``points`` (k, 3)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    center = (p.max(axis=0) + p.min(axis=0)) / 2
    half = (p.max(axis=0) - p.min(axis=0)).max() / 2 * (1 + margin)
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_zlim(center[2] - half, center[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")


def plot_configuration(
    structure: Structure, positions: ArrayLike, path: str | Path, *, title: str = ""
) -> Path:
    """Writes a PNG of one configuration and returns its path.

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> out = plot_configuration(s, s.nominal_positions, tempfile.mktemp(suffix=".png"))
        >>> out.exists()
        True
    """
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    draw_configuration(ax, structure, positions)
    set_equal_3d(ax, positions)
    ax.set_title(title)
    path = Path(path)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
