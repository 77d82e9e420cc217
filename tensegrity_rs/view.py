"""Interactive 3-D views: self-contained HTML pages (plotly, its JavaScript embedded, so a page
opens offline) that a person turns around in a browser. Rods are thick, cables thin, nodes
markers; a course view adds its plates as translucent boxes and plays the robot's morphing
run on a slider with a play button.

Every page states what it drew once plotly has rendered it: the plot's ``<div>`` gets the
attributes ``data-rods``, ``data-cables`` and ``data-nodes``, counted in the browser from the
plotted traces (the browser test reads them back from the rendered DOM).

Needs the ``view`` extra: ``pip install tensegrity_rs[view]``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs.plotting import BOX_FACES, CABLE_COLOR, ROD_COLOR, box_corners
from tensegrity_rs.structure import Structure

if TYPE_CHECKING:
    from tensegrity_rs.course import CourseResult

MAX_FRAMES = 120
"""A course view animates at most this many frames (evenly subsampled, keeping the frame
at every opening): each frame is about 5 KB of the page, plotly's JavaScript about 4.8 MB."""

NODE_SIZE = 2  # node markers in a course view, where the robot is small (pixels)
DECIMALS = 4  # coordinates in the page, in model units (0.1 mm for a metre-sized robot)

# In the browser, after plotting: count the segments of the rod and cable traces (runs of
# points between nulls) and the node markers, and write them onto the plot's div.
_COUNTS_SCRIPT = """
var gd = document.getElementById('{plot_id}');
var runs = function (xs) {
  var n = 0, open = false;
  for (var i = 0; i < xs.length; i++) {
    var gap = xs[i] === null || xs[i] === undefined || Number.isNaN(xs[i]);
    if (!gap && !open) { n++; }
    open = !gap;
  }
  return n;
};
gd.data.forEach(function (t) {
  var kind = t.meta && t.meta.kind;
  if (kind === 'rods' || kind === 'cables') { gd.setAttribute('data-' + kind, runs(t.x)); }
  if (kind === 'nodes') { gd.setAttribute('data-nodes', t.x.length); }
});
"""


def require_plotly() -> Any:
    """``plotly.graph_objects``, or an ImportError that says how to install it.

    Example:
        >>> require_plotly().__name__
        'plotly.graph_objects'
    """
    try:
        import plotly.graph_objects as go
    except ImportError as e:
        raise ImportError(
            "the interactive view needs plotly: pip install 'tensegrity_rs[view]'"
        ) from e
    return go


def _segments(x: NDArray[np.float64], pairs: NDArray[np.int64]) -> list[list[float | None]]:
    """x, y, z lists of the members ``pairs`` as segments separated by None (plotly's gaps)."""
    ends = np.round(x[pairs], DECIMALS)  # (P, 2, 3)
    gap = np.full((len(pairs), 1, 3), np.nan)
    flat = np.concatenate([ends, gap], axis=1).reshape(-1, 3)
    return [[None if np.isnan(v) else float(v) for v in flat[:, c]] for c in range(3)]


def _shape_traces(
    go: Any, structure: Structure, x: NDArray[np.float64], node_size: float = 4
) -> list[Any]:
    """Rods, cables and nodes of one configuration: the traces every frame replaces."""
    rods, cables = structure.members[structure.is_rod], structure.members[~structure.is_rod]
    traces = []
    for kind, pairs, colour, width in (
        ("rods", rods, ROD_COLOR, 9),
        ("cables", cables, CABLE_COLOR, 2),
    ):
        xs, ys, zs = _segments(x, pairs)
        traces.append(
            go.Scatter3d(
                x=xs, y=ys, z=zs, mode="lines", name=f"{kind} ({len(pairs)})",
                line={"color": colour, "width": width}, hoverinfo="name",
                meta={"kind": kind},
            )  # fmt: skip
        )
    px, py, pz = np.round(x, DECIMALS).T.tolist()  # plain JSON lists, as the members'
    traces.append(
        go.Scatter3d(
            x=px, y=py, z=pz, mode="markers", name=f"nodes ({len(x)})",
            marker={"size": node_size, "color": "black"}, meta={"kind": "nodes"},
            hovertext=[f"node {i}" for i in range(len(x))], hoverinfo="text",
        )  # fmt: skip
    )
    return traces


def _scene(points: NDArray[np.float64], margin: float = 0.1) -> dict[str, Any]:
    """Fixed axes around ``points`` (k, 3), equally scaled, so frames do not rescale."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = margin * max(float((hi - lo).max()), 1e-9)
    lo, hi = lo - pad, hi + pad
    size = hi - lo
    axes = {
        f"{name}axis": {"range": [float(a), float(b)], "title": name}
        for name, a, b in zip("xyz", lo, hi)
    }
    ratio = {name: float(s / size.max()) for name, s in zip("xyz", size)}
    return axes | {"aspectmode": "manual", "aspectratio": ratio}


def _write(fig: Any, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.write_html(
        path,
        include_plotlyjs=True,  # embedded: the page opens without network
        full_html=True,
        default_height="100%",  # the whole window
        auto_play=False,
        post_script=_COUNTS_SCRIPT,
        config={"displaylogo": False},
    )
    return path


def view_configuration(
    structure: Structure,
    positions: ArrayLike,
    path: str | Path,
    *,
    title: str | None = None,
) -> Path:
    """Writes one configuration (n, 3) as an interactive HTML page and returns its path.

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> out = view_configuration(s, s.nominal_positions, tempfile.mkdtemp() + "/six.html")
        >>> out.exists(), '"kind":"rods"' in out.read_text().replace(" ", "")
        (True, True)
    """
    go = require_plotly()
    x = np.asarray(positions, dtype=float)
    if x.shape != (structure.num_nodes, 3) or not np.isfinite(x).all():
        raise _core.TensegrityInputError(
            f"positions: must be finite with shape ({structure.num_nodes}, 3), got {x.shape}"
        )
    fig = go.Figure(_shape_traces(go, structure, x))
    fig.update_layout(
        title=title if title is not None else repr(structure),
        scene=_scene(x),
        margin={"l": 0, "r": 0, "b": 0, "t": 40},
    )
    return _write(fig, path)


def _plates(go: Any, course: Any) -> Any:
    """All plates of ``course`` as one translucent mesh (two triangles per box face)."""
    boxes = [box for k in range(len(course.openings)) for box in course.plates(k)]
    corners = np.vstack([box_corners(b) for b in boxes])
    quads = np.array([[8 * b + c for c in face] for b in range(len(boxes)) for face in BOX_FACES])
    tri = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return go.Mesh3d(
        x=corners[:, 0], y=corners[:, 1], z=corners[:, 2], i=tri[:, 0], j=tri[:, 1],
        k=tri[:, 2], color="#969696", opacity=0.3, flatshading=True, name="plates",
        showlegend=True, hoverinfo="name",
    )  # fmt: skip


def _key_frames(result: CourseResult) -> dict[int, int]:
    """Frame index -> opening index: the frame nearest each opening's certified placement."""
    frames = result.frames
    out = {}
    for r in result.openings:
        world = r.morph.positions[0] + r.placement
        out[int(np.abs(frames - world).max(axis=(1, 2)).argmin())] = r.index
    return out


def frame_indices(count: int, keep: list[int], limit: int = MAX_FRAMES) -> NDArray[np.int64]:
    """At most ``limit`` frame indices of ``count``, evenly spread, first, last and ``keep``
    always among them (so the limit is exceeded only by ``keep``).

    Example:
        >>> frame_indices(10, [4], limit=4).tolist()
        [0, 3, 4, 6, 9]
        >>> len(frame_indices(50, []))
        50
    """
    even = np.linspace(0, count - 1, min(count, limit)).round().astype(np.int64)
    return np.unique(np.concatenate([even, np.asarray(keep, dtype=np.int64)]))


def view_course(result: CourseResult, path: str | Path) -> Path:
    """Writes a course run as an interactive HTML page: plates, the path, every opening's
    label, and the robot's frames on a slider with play and pause. Runs of more than
    :data:`MAX_FRAMES` frames are subsampled evenly (keeping the frame at every opening);
    the page's title says how many of how many it shows.

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = run_course(s, preset_course(s), steps=2, frames_per_segment=2)
        >>> view_course(r, tempfile.mkdtemp() + "/slots.html").stat().st_size > 1e6
        True
    """
    go = require_plotly()
    course, structure = result.course, result.structure
    keys = _key_frames(result)
    shown = frame_indices(len(result.frames), list(keys), MAX_FRAMES)
    frames = result.frames[shown]
    path_line = course.path
    labels = np.array([o.position for o in course.openings])
    above = np.where(np.arange(len(labels)) % 2 == 0, 1.0, -1.0)  # alternate: labels apart
    labels[:, 2] += above * (course.plate_size / 2 + 0.15)
    texts = [
        f"{r.index}: {course.openings[r.index].size()}, clearance {r.clearance:+.4f}"
        for r in result.openings
    ]
    static = [
        _plates(go, course),
        go.Scatter3d(
            x=path_line[:, 0], y=path_line[:, 1], z=path_line[:, 2], mode="lines",
            line={"color": "black", "width": 2, "dash": "dash"}, name="path", hoverinfo="skip",
        ),
        go.Scatter3d(
            x=labels[:, 0], y=labels[:, 1], z=labels[:, 2], mode="text", text=texts,
            name="openings", textfont={"color": ["green" if r.fitted else "red"
                                                 for r in result.openings]},
        ),
    ]  # fmt: skip
    fig = go.Figure(_shape_traces(go, structure, frames[0], NODE_SIZE) + static)
    names = [f"{f}" + (f" (opening {keys[int(f)]})" if int(f) in keys else "") for f in shown]
    fig.frames = [
        go.Frame(data=_shape_traces(go, structure, x, NODE_SIZE), traces=[0, 1, 2], name=name)
        for x, name in zip(frames, names)
    ]
    play = {"frame": {"duration": 80, "redraw": True}, "fromcurrent": True,
            "transition": {"duration": 0}}  # fmt: skip
    still = {"frame": {"duration": 0, "redraw": True}, "mode": "immediate",
             "transition": {"duration": 0}}  # fmt: skip
    corners = np.vstack(
        [box_corners(b) for k in range(len(course.openings)) for b in course.plates(k)]
    )
    total = len(result.frames)
    subsampled = f", {len(shown)} of {total} frames" if len(shown) < total else ""
    fig.update_layout(
        title=f"course {course.name}: {len(course.openings)} openings, "
        f"{'passed' if result.passed else 'not passed'}{subsampled}",
        scene=_scene(np.vstack([result.frames.reshape(-1, 3), corners, labels]))
        | {"camera": {"eye": {"x": 0.1, "y": -0.75, "z": 0.35}}},  # from the side, above
        margin={"l": 0, "r": 0, "b": 0, "t": 40},
        updatemenus=[{
            "type": "buttons", "direction": "left", "x": 0.0, "y": 0.0, "xanchor": "left",
            "yanchor": "top", "pad": {"t": 10, "r": 10},
            "buttons": [{"label": "play", "method": "animate", "args": [None, play]},
                        {"label": "pause", "method": "animate", "args": [[None], still]}],
        }],
        sliders=[{
            "x": 0.16, "y": 0.0, "len": 0.84, "yanchor": "top", "pad": {"t": 10},
            "currentvalue": {"prefix": "frame ", "font": {"size": 12, "color": "#444"}},
            "font": {"color": "rgba(0,0,0,0)"},  # no label under each of the many ticks
            "steps": [{"label": name, "method": "animate", "args": [[name], still]}
                      for name in names],
        }],
    )  # fmt: skip
    return _write(fig, path)
