"""Matplotlib figures: configurations in 3-D (rods thick, cables thin), and the predictor
study (learning curves, accuracy per layout, overfitting), which draw on Agg canvases and
take the polars tables that :mod:`tensegrity_rs.evaluation` writes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files, not windows: figures are written for reports

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import polars as pl  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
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
        >>> out = plot_configuration(s, s.nominal_positions, tempfile.mkdtemp() + "/figure.png")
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


# The six faces of a box as quads of corner indices (see box_corners), each in cyclic order.
BOX_FACES = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))


def box_corners(box) -> np.ndarray:
    """The (8, 3) corners of an oriented box (centre, axes (3, 3) rows, half extents), as
    :meth:`Course.plates <tensegrity_rs.course.Course.plates>` gives them.

    Example:
        >>> box_corners((np.zeros(3), np.eye(3), np.ones(3)))[[0, 7]].tolist()
        [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]
    """
    centre, axes, half = box
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    return centre + (signs * half) @ axes


def _box_faces(box) -> list[np.ndarray]:
    corners = box_corners(box)
    return [corners[list(f)] for f in BOX_FACES]


def draw_plates(ax, course, indices=None, *, alpha: float = 0.25) -> None:
    """Draws the plate pairs of a course as translucent slabs on a 3-D axis."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    for k in range(len(course.openings)) if indices is None else indices:
        for box in course.plates(k):
            ax.add_collection3d(
                Poly3DCollection(
                    _box_faces(box),
                    facecolor="#969696",
                    edgecolor="#525252",
                    linewidths=0.3,
                    alpha=alpha,
                )  # fmt: skip
            )


def opening_figure(result, k: int) -> Figure:
    """The figure of :func:`plot_opening`: a perspective view, and the view along the path
    (x), which looks into the gap; there the x axis points at the viewer, so it has no
    ticks (their labels would all fall on one spot). At most four ticks per axis keep the
    labels of the foreshortened axes apart.

    Example:
        >>> import tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = run_course(s, preset_course(s), steps=4, frames_per_segment=4)
        >>> side = opening_figure(r, 0).axes[1]
        >>> len(side.get_xticks()), side.get_title()
        (0, 'along the path (x points at you)')
    """
    from matplotlib.ticker import MaxNLocator, NullLocator

    o = result.course.openings[k]
    r = result.openings[k]
    world = r.morph.positions[0] + r.placement
    fig = Figure(figsize=(10, 5))
    FigureCanvasAgg(fig)
    for view, (elev, azim) in enumerate([(18, -60), (0, 0)]):
        ax = fig.add_subplot(1, 2, view + 1, projection="3d")
        draw_plates(ax, result.course, [k])
        draw_configuration(ax, result.structure, world)
        around = 0.45 * result.course.plate_size * np.eye(3)  # most of the plates in view
        set_equal_3d(ax, np.vstack([world, o.position + around, o.position - around]))
        ax.view_init(elev=elev, azim=azim)
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MaxNLocator(4))
    side = fig.axes[1]
    side.xaxis.set_major_locator(NullLocator())
    side.set_xlabel("")
    side.set_title("along the path (x points at you)", fontsize=9)
    fig.suptitle(
        f"{'window' if hasattr(o, 'outline') else 'opening'} {k}: normal ({o.normal[0]:+.2f}, "
        f"{o.normal[1]:+.2f}, {o.normal[2]:+.2f}), {o.size()}, robot width {r.morph.width[0]:.3f}, "
        f"clearance {r.clearance:+.4f} ({r.morph.source[0]})"
    )
    return fig


def plot_opening(result, k: int, path: str | Path) -> Path:
    """The robot inside opening k between its two plates (the paper's Fig. 1), two views
    (see :func:`opening_figure`), written as a PNG.

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = run_course(s, preset_course(s), steps=4, frames_per_segment=4)
        >>> plot_opening(r, 0, tempfile.mkdtemp() + "/figure.png").exists()
        True
    """
    path = Path(path)
    opening_figure(result, k).savefig(path, dpi=110, bbox_inches="tight")
    return path


def plot_course(result, path: str | Path) -> Path:
    """The whole course from above (x-y) and from the side (x-z): plates, path, robot.

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = run_course(s, preset_course(s), steps=4, frames_per_segment=4)
        >>> plot_course(r, tempfile.mkdtemp() + "/figure.png").exists()
        True
    """
    from matplotlib.patches import Polygon

    course = result.course
    fig, axes = plt.subplots(2, 1, figsize=(12, 3.4), sharex=True, layout="constrained")
    for ax, (u, v), label in zip(
        axes, [(0, 1), (0, 2)], ["from above (x-y)", "from the side (x-z)"]
    ):
        for k in range(len(course.openings)):
            for box in course.plates(k):
                corners = np.vstack(_box_faces(box))[:, [u, v]]
                hull = _convex_hull_2d(corners)
                ax.add_patch(Polygon(hull, closed=True, color="#969696", alpha=0.5, lw=0))
        for frame in result.frames[:: max(1, len(result.frames) // 40)]:
            ax.plot(frame[:, u], frame[:, v], ".", color="#bdbdbd", ms=1)
        for r in result.openings:
            world = r.morph.positions[0] + r.placement
            for (i, j), rod in zip(result.structure.members, result.structure.is_rod):
                ax.plot(world[[i, j], u], world[[i, j], v], color=ROD_COLOR if rod else CABLE_COLOR,
                        lw=2.0 if rod else 0.6)  # fmt: skip
            ax.annotate(f"{r.index}: {r.clearance:+.3f}", world[:, [u, v]].max(axis=0),
                        fontsize=8, color="green" if r.fitted else "red")  # fmt: skip
        ax.plot(course.path[:, u], course.path[:, v], "--", color="k", lw=0.6)
        ax.set_aspect("equal")
        ax.set_ylabel("xyz"[v])
        ax.set_title(label, fontsize=10)
    axes[-1].set_xlabel("x (along the path)")
    fig.suptitle(f"course {course.name}: every opening's configuration, labelled with clearance")
    path = Path(path)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Monotone-chain hull of 2-D points, counter-clockwise."""
    pts = sorted(map(tuple, np.round(points, 12)))
    cross = lambda o, a, b: (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])  # noqa: E731
    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def animate_course(result, path: str | Path, *, fps: int = 12) -> Path:
    """A GIF of the robot passing through the course (matplotlib + Pillow).

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = run_course(s, preset_course(s), steps=2, frames_per_segment=2)
        >>> animate_course(r, tempfile.mkdtemp() + "/course.gif").exists()
        True
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    course, frames = result.course, result.frames
    fig = plt.figure(figsize=(8, 4.5))
    ax = fig.add_subplot(projection="3d")

    def draw(f: int):
        ax.cla()
        draw_plates(ax, course)
        draw_configuration(ax, result.structure, frames[f])
        centre, side = frames[f].mean(axis=0), course.plate_size  # the view scales with it
        ax.set_xlim(centre[0] - 1.5 * side, centre[0] + 1.5 * side)
        ax.set_ylim(-0.75 * side, 0.75 * side)
        ax.set_zlim(-0.75 * side, 0.75 * side)
        ax.set_box_aspect((2, 1, 1))
        ax.view_init(elev=22, azim=-65)
        ax.set_title(f"{course.name}: frame {f + 1}/{len(frames)}", fontsize=9)
        return []

    animation = FuncAnimation(fig, draw, frames=len(frames), blit=False)
    path = Path(path)
    animation.save(path, writer=PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    return path


# The predictor study ---------------------------------------------------------------------
def _figure(width: float, height: float, rows: int = 1, cols: int = 1) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).reshape(-1)
    return fig, axes


def _save(fig: Figure, path: str | Path | None) -> Figure:
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=130)
    return fig


def plot_learning_curves(
    history: pl.DataFrame,
    layouts: Sequence[str],
    path: str | Path | None = None,
    protocol: str | None = None,
) -> Figure:
    """Training and validation MSE against epoch, one panel per layout (the paper's Fig. 2).

    Lines are the mean over repeats, bands the range (min to max) over repeats.

    Example:
        >>> h = pl.DataFrame({"protocol": ["p"] * 4, "layout": ["10"] * 4,
        ...     "repeat": [0, 0, 1, 1], "epoch": [0, 1, 0, 1], "train_fraction": [1.0] * 4,
        ...     "train_mse": [1.0, .5, 1.1, .6], "val_mse": [1.2, .7, 1.3, .8]})
        >>> len(plot_learning_curves(h, ["10"]).axes)
        1
    """
    data = history.filter(pl.col("train_fraction") == 1.0)
    if protocol is not None:
        data = data.filter(pl.col("protocol") == protocol)
    fig, axes = _figure(4.2 * len(layouts), 3.4, 1, len(layouts))
    for ax, layout in zip(axes, layouts, strict=True):
        sub = data.filter(pl.col("layout") == layout)
        for key, colour, name in (("train_mse", "C0", "training"), ("val_mse", "C3", "validation")):
            g = (
                sub.group_by("epoch")
                .agg(
                    pl.col(key).mean().alias("mean"),
                    pl.col(key).min().alias("lo"),
                    pl.col(key).max().alias("hi"),
                )
                .sort("epoch")
            )
            ep = g["epoch"].to_numpy() + 1
            ax.plot(ep, g["mean"].to_numpy(), color=colour, label=f"{name} (mean)")
            ax.fill_between(ep, g["lo"].to_numpy(), g["hi"].to_numpy(), color=colour, alpha=0.25)
        runs = sub["repeat"].n_unique()
        ax.set(
            title=f"[{layout.replace('-', ' ')}] ({runs} runs, band: range)",
            xlabel="epoch",
            ylabel="MSE (standardised outputs)",
            yscale="log",
        )
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    return _save(fig, path)


PAPER_BEST_ACCURACY = 0.923  # the paper's Table 1, [80 80 60 50]


def plot_accuracy_per_layout(runs: pl.DataFrame, path: str | Path | None = None) -> Figure:
    """FK-verified accuracy, mean +/- std over repeats, full training sets only. Left: per
    layout, for every protocol that trained several layouts (the Table-1 grid). Right: every
    protocol at the layout most of them share, sorted, beside the paper's best (92.3%).

    Example:
        >>> r = pl.DataFrame({"protocol": ["p", "p", "q"], "layout": ["10", "20", "20"],
        ...     "train_fraction": [1.0, 1.0, 1.0], "accuracy": [0.8, 0.9, 0.95]})
        >>> len(plot_accuracy_per_layout(r).axes), len(plot_accuracy_per_layout(r[1:]).axes)
        (2, 1)
    """
    from tensegrity_rs.evaluation import with_run_defaults
    from tensegrity_rs.training import LAYOUTS

    data = with_run_defaults(runs).filter(
        (pl.col("train_fraction") == 1.0) & (pl.col("method") == "network")
    )
    stats = data.group_by(["protocol", "layout"], maintain_order=True).agg(
        (100 * pl.col("accuracy").mean()).alias("m"),
        (100 * pl.col("accuracy").std()).fill_null(0.0).alias("s"),
    )
    grids = sorted(p for p, n in stats.group_by("protocol").len().iter_rows() if n > 1)
    shared = stats.group_by("layout").len().sort("len", descending=True)["layout"][0]
    fig, axes = _figure(16 if grids else 7, 4.4, 1, 2 if grids else 1)
    if grids:  # one panel per layout only where a protocol trained several layouts
        present = set(stats.filter(pl.col("protocol").is_in(grids))["layout"])
        layouts = [name for name in LAYOUTS if name in present]
        width = 0.8 / len(grids)
        for i, proto in enumerate(grids):
            rows = stats.filter(pl.col("protocol") == proto).iter_rows(named=True)
            by = {r["layout"]: r for r in rows}
            xs = [j + (i - (len(grids) - 1) / 2) * width for j in range(len(layouts))]
            means = [by[n]["m"] if n in by else np.nan for n in layouts]
            stds = [by[n]["s"] if n in by else 0.0 for n in layouts]
            axes[0].bar(xs, means, width, yerr=stds, capsize=2, label=proto)
        axes[0].set_xticks(
            range(len(layouts)), [f"[{n.replace('-', ' ')}]" for n in layouts], rotation=45
        )
        axes[0].set(ylabel="FK-verified accuracy (%)", title="Accuracy per hidden layout")
        axes[0].grid(axis="y", alpha=0.3)
        axes[0].legend(fontsize=8)
    at = stats.filter(pl.col("layout") == shared).sort("m")
    ax = axes[-1]
    ax.barh(range(len(at)), at["m"].to_numpy(), xerr=at["s"].to_numpy(), capsize=3)
    ax.set_yticks(range(len(at)), at["protocol"].to_list())
    ax.axvline(100 * PAPER_BEST_ACCURACY, color="k", ls="--", lw=1, label="paper's best")
    ax.set(
        xlabel="FK-verified accuracy (%)",
        title=f"Protocols at [{shared.replace('-', ' ')}]",
        xlim=(max(0.0, float(at["m"].min()) - 10), 100),
    )
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_accuracy_by_difficulty(
    runs: pl.DataFrame, path: str | Path | None = None, layout: str = "80-80-60-50"
) -> Figure:
    """FK-verified accuracy against the opening's difficulty, one column per opening
    distribution: solid lines for each protocol's network at ``layout`` (pooled over its
    repeats), dashed for the baselines (pooled over the protocols of that distribution).
    Top row per bin of slack ``h / w_nominal`` (left of the dotted line the openings need
    morphing), bottom row per bin of ``h / w_tightest``. Bins with fewer than 5 openings
    are left out.

    Example:
        >>> r = pl.DataFrame({"protocol": ["p"], "layout": ["10"], "method": ["network"],
        ...     "distribution": ["tight"], "train_fraction": [1.0], "repeat": [0],
        ...     "slack_correct": [[0, 0, 0, 0, 0, 1, 2, 3, 0, 0]],
        ...     "slack_total": [[0, 0, 0, 0, 0, 2, 2, 3, 0, 0]],
        ...     "tightness_correct": [[0] * 9], "tightness_total": [[0] * 9]})
        >>> len(plot_accuracy_by_difficulty(r, layout="10").axes)
        2
    """
    from tensegrity_rs.evaluation import (
        SLACK_EDGES,
        TIGHTNESS_EDGES,
        _bin_label,
        _layout_name,
        difficulty_frame,
    )

    kinds = (
        ("slack", SLACK_EDGES, "h / w_nominal"),
        ("tightness", TIGHTNESS_EDGES, "h / w_tightest"),
    )
    frames = {}
    for kind, _, _ in kinds:
        frame = difficulty_frame(runs, kind).filter(pl.col("train_fraction") == 1.0)
        nets = frame.filter((pl.col("method") == "network") & (pl.col("layout") == layout))
        baselines = (
            frame.filter(pl.col("method") != "network")
            .group_by(["distribution", "layout", "bin"], maintain_order=True)
            .agg(pl.col("correct").sum(), pl.col("total").sum(), pl.col("openings").sum())
            .with_columns(pl.lit("baseline").alias("protocol"))
        )
        keep = ["protocol", "distribution", "layout", "bin", "correct", "total", "openings"]
        frames[kind] = pl.concat([nets.select(keep), baselines.select(keep)]).filter(
            pl.col("openings") >= 5
        )
    dists = list(dict.fromkeys(frames["slack"]["distribution"])) or ["-"]
    fig, axes = _figure(6.5 * len(dists), 7.5, 2, len(dists))
    axes = axes.reshape(2, len(dists))
    for row, (kind, edges, name) in enumerate(kinds):
        for col, dist in enumerate(dists):
            ax = axes[row, col]
            sub = frames[kind].filter(pl.col("distribution") == dist)
            for (proto, lay), g in sub.group_by(["protocol", "layout"], maintain_order=True):
                g = g.sort("bin")
                accuracy = 100 * g["correct"].to_numpy() / g["total"].to_numpy()
                style, label = ("--", _layout_name(lay)) if proto == "baseline" else ("-o", proto)
                ax.plot(g["bin"].to_numpy(), accuracy, style, ms=3, label=label)
            if kind == "slack":
                ax.axvline(SLACK_EDGES.index(1.0) - 0.5, color="k", ls=":", lw=1)
            ticks = range(len(edges) - 1)
            ax.set_xticks(ticks, [_bin_label(lo, hi) for lo, hi in zip(edges[:-1], edges[1:])],
                          rotation=40, ha="right", fontsize=7)  # fmt: skip
            title = f"{dist} openings: accuracy by {kind}, {_layout_name(layout)}"
            ax.set(ylim=(-3, 103), xlabel=name, ylabel="FK-verified accuracy (%)", title=title)
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=6)
    return _save(fig, path)


def plot_histograms(
    samples: Mapping[str, ArrayLike],
    path: str | Path | None = None,
    *,
    xlabel: str = "",
    title: str = "",
    marks: Mapping[str, float] | None = None,
    bins: int = 40,
) -> Figure:
    """Overlaid histograms of named samples on shared bins (e.g. the inverse-fitting widths
    by SVD and exact), with dotted vertical lines at the named ``marks``.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> fig = plot_histograms({"a": rng.normal(size=50), "b": rng.normal(1, 1, 50)},
        ...                       marks={"zero": 0.0})
        >>> len(fig.axes)
        1
    """
    data = {name: np.asarray(v, dtype=float).reshape(-1) for name, v in samples.items()}
    values = np.concatenate([v[np.isfinite(v)] for v in data.values()])
    edges = np.histogram_bin_edges(values if values.size else [0.0, 1.0], bins=bins)
    fig, (ax,) = _figure(6, 3.4)
    for name, v in data.items():
        ax.hist(v[np.isfinite(v)], bins=edges, alpha=0.55, label=f"{name} ({v.size})")
    for k, (name, x) in enumerate((marks or {}).items()):
        ax.axvline(x, color=f"C{k + 2}", ls=":", lw=1.2, label=name)
    ax.set(xlabel=xlabel, ylabel="count", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


DEPTH_FAMILY = ("80", "80-80", "80-80-80-80", "80-80-80-80-80")


def plot_overfitting(
    runs: pl.DataFrame,
    history: pl.DataFrame,
    path: str | Path | None = None,
    depth_layouts: Sequence[str] = DEPTH_FAMILY,
) -> Figure:
    """Where overfitting starts: final training and validation MSE, and the FK-verified
    accuracy, against depth (the layouts ``depth_layouts``, full training set) and against
    the training-set share (every layout trained at several shares).

    Example:
        >>> r = pl.DataFrame({"protocol": ["p"] * 2, "layout": ["80", "80-80"], "depth": [1, 2],
        ...     "repeat": [0, 0], "train_fraction": [1.0, 1.0], "accuracy": [0.8, 0.9]})
        >>> h = pl.DataFrame({"protocol": ["p"] * 2, "layout": ["80", "80-80"],
        ...     "depth": [1, 2], "repeat": [0, 0], "epoch": [0, 0], "train_fraction": [1.0, 1.0],
        ...     "train_mse": [.5, .4], "val_mse": [.6, .5]})
        >>> len(plot_overfitting(r, h).axes)
        4
    """
    from tensegrity_rs.evaluation import final_errors, with_run_defaults

    runs = with_run_defaults(runs).filter(pl.col("method") == "network")
    last = final_errors(history)
    in_family = pl.col("layout").is_in(list(depth_layouts)) & (pl.col("train_fraction") == 1.0)
    study = sorted(set(runs.filter(pl.col("train_fraction") < 1.0)["layout"]))
    in_study = pl.col("layout").is_in(study)
    fig, axes = _figure(10, 7, 2, 2)
    for col, (key, sub_runs, sub_last, xlabel) in enumerate(
        [
            (
                "depth",
                runs.filter(in_family),
                last.filter(in_family),
                f"hidden layers (of {', '.join(f'[{n}]' for n in depth_layouts)})".replace(
                    "-", " "
                ),
            ),
            (
                "train_fraction",
                runs.filter(in_study),
                last.filter(in_study),
                f"share of the training split ({', '.join(f'[{n}]' for n in study)})".replace(
                    "-", " "
                ),
            ),
        ]
    ):
        for proto in dict.fromkeys(sub_runs["protocol"]):
            lp = sub_last.filter(pl.col("protocol") == proto)
            rp = sub_runs.filter(pl.col("protocol") == proto)
            if lp[key].n_unique() < 2:
                continue
            for metric, style in (("train_mse", "--"), ("val_mse", "-")):
                g = (
                    lp.group_by(key)
                    .agg(pl.col(metric).mean().alias("m"), pl.col(metric).std().alias("s"))
                    .sort(key)
                )
                axes[col].errorbar(
                    g[key].to_numpy(),
                    g["m"].to_numpy(),
                    yerr=g["s"].fill_null(0).to_numpy(),
                    fmt="o" + style,
                    capsize=3,
                    label=f"{proto}: {metric.replace('_mse', '')}",
                )
            g = rp.group_by(key).agg(
                pl.col("accuracy").mean().alias("m"), pl.col("accuracy").std().alias("s")
            )
            g = g.sort(key)
            axes[2 + col].errorbar(
                g[key].to_numpy(),
                100 * g["m"].to_numpy(),
                yerr=100 * g["s"].fill_null(0).to_numpy(),
                fmt="o-",
                capsize=3,
                label=proto,
            )
        axes[col].set(xlabel=xlabel, ylabel="MSE at the last epoch", yscale="log")
        axes[2 + col].set(xlabel=xlabel, ylabel="FK-verified accuracy (%)")
        for ax in (axes[col], axes[2 + col]):
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    axes[0].set_title("against depth")
    axes[1].set_title("against training-set size")
    return _save(fig, path)


def load_study(results: str | Path) -> tuple[pl.DataFrame, pl.DataFrame] | None:
    """Every run and every history under ``results`` (the ``--out`` of ``tensegrity train``:
    ``*/runs.parquet`` and ``*/history.parquet``), or None when there are none.

    Example:
        >>> import tempfile
        >>> load_study(tempfile.mkdtemp()) is None
        True
    """
    runs_files = sorted(Path(results).glob("*/runs.parquet"))
    if not runs_files:
        return None
    runs = pl.concat([pl.read_parquet(f) for f in runs_files], how="diagonal_relaxed")
    history = pl.concat(
        [pl.read_parquet(f.with_name("history.parquet")) for f in runs_files],
        how="diagonal_relaxed",
    )
    return runs, history


def render_study(
    runs: pl.DataFrame,
    history: pl.DataFrame,
    out: str | Path,
    curve_layouts: Sequence[str] = ("80", "80-80", "80-80-80-80"),
    headline: Sequence[str] | None = None,
) -> dict[str, Path]:
    """Write the study figures of a set of runs and histories (see :func:`load_study`) as
    PNGs into ``out``: accuracy per layout and protocol, overfitting, accuracy by
    difficulty (of the ``headline`` protocols, default all) and learning curves per
    protocol. Returns the paths by name.

    ``python -m tensegrity_rs.plotting RESULTS OUT [P1,P2,...]`` loads ``RESULTS`` (the
    ``--out`` of ``tensegrity train``), renders into ``OUT``, then prints Table 1 of every
    run, the headline table and the accuracy by slack and by tightness of the headline
    protocols ``P1,P2,...`` (default: all), the early-stopping comparison and the final
    training and validation errors.

    Example:
        >>> import tempfile
        >>> r = pl.DataFrame({"protocol": ["p"] * 2, "layout": ["80", "80-80"],
        ...     "depth": [1, 2], "repeat": [0, 0], "train_fraction": [1.0] * 2,
        ...     "accuracy": [0.8, 0.9]})
        >>> h = pl.DataFrame({"protocol": ["p"] * 2, "layout": ["80", "80-80"],
        ...     "depth": [1, 2], "repeat": [0, 0], "epoch": [0, 0], "train_fraction": [1.0] * 2,
        ...     "train_mse": [.5, .4], "val_mse": [.6, .5]})
        >>> sorted(render_study(r, h, tempfile.mkdtemp()))
        ['accuracy', 'curves-p', 'overfitting']
    """
    out = Path(out)
    paths = {
        "accuracy": out / "predictor_accuracy.png",
        "overfitting": out / "predictor_overfitting.png",
    }
    plot_accuracy_per_layout(runs, paths["accuracy"])
    plot_overfitting(runs, history, paths["overfitting"])
    if "slack_total" in runs.columns:
        paths["difficulty"] = out / "predictor_difficulty.png"
        chosen = runs if headline is None else runs.filter(pl.col("protocol").is_in(headline))
        plot_accuracy_by_difficulty(chosen, paths["difficulty"])
    for proto in dict.fromkeys(history["protocol"]):
        present = set(history.filter(pl.col("protocol") == proto)["layout"])
        layouts = [name for name in curve_layouts if name in present] or sorted(present)[:3]
        if layouts:
            paths[f"curves-{proto}"] = out / f"predictor_curves_{proto}.png"
            plot_learning_curves(history, layouts, paths[f"curves-{proto}"], protocol=proto)
    return paths


if __name__ == "__main__":
    import sys

    from tensegrity_rs.evaluation import (
        difficulty_table,
        headline_table,
        overfitting_table,
        stopping_table,
        table1,
    )

    study = load_study(sys.argv[1])
    if study is None:
        sys.exit(f"no */runs.parquet under {sys.argv[1]}")
    runs, history = study
    headline = sys.argv[3].split(",") if len(sys.argv) > 3 else None
    for name, file in render_study(runs, history, sys.argv[2], headline=headline).items():
        print(f"{name}: {file}")
    chosen = runs if headline is None else runs.filter(pl.col("protocol").is_in(headline))
    print(
        table1(runs),
        headline_table(chosen),
        difficulty_table(chosen, "slack"),
        difficulty_table(chosen, "tightness"),
        stopping_table(history),
        overfitting_table(history),
        sep="\n\n",
    )
