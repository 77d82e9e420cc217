"""Windows: openings bounded in two or more directions (a hole in a wall).

A :class:`Window` is a wall through ``position`` with unit ``normal`` (the travel direction
crosses it) and a convex ``outline`` in the wall's 2-D coordinates ``(u, v)``: ``v`` is the
in-plane ``up`` axis and ``u = v x normal``. The robot passes it translating along the
normal exactly when, after some translation in the wall's plane, every node lies in the
infinite prism over the outline (the polytope fit of eq. 8 with faces parallel to the
normal; nodes suffice since the prism is convex). Its *excess* is the least uniform offset
of the faces that admits every node (<= 0: it passes, every node at least ``-excess``
inside every face); the window's *clearance* is ``-2 x excess``, which for a rectangle is
the smaller of its two slabs' ``h - width``.

:func:`certify_windows` certifies against every face at once (Rust ``morph::Passage``);
the proposal is the slab predictor's for the window's most restrictive slab
(:attr:`Window.narrowest`). Run ``python -m tensegrity_rs.windows`` for the certified
share on random windows of decreasing size (:func:`window_study`).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import DEFAULTS, SEED_MAX, floats, integer, real, structure_arg
from tensegrity_rs._checks import threads as _threads
from tensegrity_rs._summary import span
from tensegrity_rs.morphing import MorphResult, _bounds
from tensegrity_rs.openings import unit_directions
from tensegrity_rs.structure import Structure

MAX_VERTICES = 32
"""Most vertices of an outline (the exact excess enumerates triples of faces)."""

MIN_LENGTH, MAX_LENGTH = 1e-9, 1e9
"""The sane range of lengths, in the course's units: every coordinate (a position, an
outline vertex) at most ``MAX_LENGTH`` in magnitude, every size (a rectangle's width and
height, ``thickness``, ``extent``, an outline's extent across) from ``MIN_LENGTH`` to
``MAX_LENGTH``. Within it squares and products of lengths neither overflow nor underflow."""

UNIT_TOLERANCE = 1e-15
"""A direction whose length is within this of 1 is kept as given (not renormalised), so
that a written course reads back with the same floats."""


def _error(message: str) -> _core.TensegrityInputError:
    return _core.TensegrityInputError(message)


def _cross2(a: NDArray, b: NDArray) -> NDArray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _segments_touch(p, q, r, s, tol: float) -> bool:
    """Whether the closed segments pq and rs share a point (collinear overlaps included)."""
    d1, d2 = q - p, s - r
    o1, o2 = _cross2(d1, r - p), _cross2(d1, s - p)
    o3, o4 = _cross2(d2, p - r), _cross2(d2, q - r)
    if ((o1 > tol and o2 < -tol) or (o1 < -tol and o2 > tol)) and (
        (o3 > tol and o4 < -tol) or (o3 < -tol and o4 > tol)
    ):
        return True

    def on(a, b, c, o) -> bool:  # c on segment ab, given cross(b - a, c - a) = o
        return (
            abs(o) <= tol
            and min(a[0], b[0]) - tol <= c[0] <= max(a[0], b[0]) + tol
            and (min(a[1], b[1]) - tol <= c[1] <= max(a[1], b[1]) + tol)
        )

    return on(p, q, r, o1) or on(p, q, s, o2) or on(r, s, p, o3) or on(r, s, q, o4)


def _coordinates(values: NDArray, name: str) -> None:
    """Finite coordinates within :data:`MAX_LENGTH` of zero, else an error naming ``name``."""
    if not np.isfinite(values).all():
        raise _error(f"{name}: must be finite, got {values.tolist()}")
    big = float(np.abs(values).max(initial=0.0))
    if big > MAX_LENGTH:
        raise _error(
            f"{name}: coordinates must be at most {MAX_LENGTH:g} in magnitude (course units), "
            f"got {big:g}"
        )


def _size(value: object, name: str) -> float:
    """A size: a real number from :data:`MIN_LENGTH` to :data:`MAX_LENGTH`."""
    v = real(value, name)
    if not (np.isfinite(v) and v > 0):
        raise _error(f"{name}: must be finite and > 0, got {v}")
    if not MIN_LENGTH <= v <= MAX_LENGTH:
        raise _error(
            f"{name}: must be from {MIN_LENGTH:g} to {MAX_LENGTH:g} (course units), got {v:g}"
        )
    return v


def check_outline(outline: ArrayLike, name: str = "outline") -> NDArray[np.float64]:
    """A window outline (V, 2) validated and ordered counter-clockwise.

    At least 3 and at most :data:`MAX_VERTICES` finite vertices within :data:`MAX_LENGTH`
    of the origin, none repeated, at least :data:`MIN_LENGTH` across, a simple polygon (no
    two edges cross or touch except neighbours at their shared vertex), nonzero area,
    convex (the certificate is a fit into the convex prism over it), no three consecutive
    vertices on a line, and the origin (the window's position) strictly inside. The
    tolerances are relative to the outline's own size, about its own centre, so a shape is
    judged alike at any scale and anywhere (a unit triangle far from the origin is refused
    for not containing it, not for its area).

    Example:
        >>> check_outline([[1, -1], [-1, -1], [-1, 1], [1, 1]]).tolist()[0]
        [1.0, 1.0]
        >>> check_outline([[0, 0], [1, 0], [0, 1], [1, 1]])  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        tensegrity_rs._core.TensegrityInputError: outline: edges 1 and 3 cross (the outline is ...)
    """
    p = floats(outline, name)
    if p.ndim != 2 or p.shape[1] != 2:
        raise _error(f"{name}: must have shape (V, 2) (u, v vertices), got {p.shape}")
    v = len(p)
    if not 3 <= v <= MAX_VERTICES:
        raise _error(f"{name}: needs 3 to {MAX_VERTICES} vertices, got {v}")
    if not np.isfinite(p).all():
        raise _error(f"{name}: vertices must be finite")
    _coordinates(p, name)
    # The shape about its own centre and size: tolerances scale with the polygon.
    q = p - (p.max(axis=0) + p.min(axis=0)) / 2
    scale = float(np.abs(q).max())
    tol = 1e-12 * scale
    for i in range(v):
        for j in range(i + 1, v):
            if np.abs(p[i] - p[j]).max() <= tol:
                raise _error(f"{name}: vertices {i} and {j} are the same point")
    if 2 * scale < MIN_LENGTH:
        raise _error(f"{name}: is {2 * scale:g} across, less than {MIN_LENGTH:g} (course units)")
    for i in range(v):
        for j in range(i + 1, v):
            if j == i + 1 or (i == 0 and j == v - 1):
                continue  # neighbours share a vertex
            if _segments_touch(q[i], q[(i + 1) % v], q[j], q[(j + 1) % v], tol * scale):
                raise _error(
                    f"{name}: edges {i} and {j} cross (the outline is not a simple polygon)"
                )
    area = 0.5 * float(_cross2(q, np.roll(q, -1, axis=0)).sum())
    if abs(area) <= 1e-12 * scale**2:
        raise _error(f"{name}: has zero area")
    if area < 0:
        p = p[::-1].copy()
    turn = _cross2(p - np.roll(p, 1, axis=0), np.roll(p, -1, axis=0) - p)
    edges = np.linalg.norm(p - np.roll(p, 1, axis=0), axis=1)
    straight = np.abs(turn) <= 1e-9 * edges * np.roll(edges, -1)
    if (turn < 0).any() and not straight[turn < 0].all():
        k = int(np.argmax(turn < 0 & ~straight))
        raise _error(
            f"{name}: is not convex (at vertex {k} as given up to orientation); a window's "
            "certificate is a fit into the convex prism over its outline, so give a convex "
            "outline (or its convex part)"
        )
    if straight.any():
        raise _error(f"{name}: three consecutive vertices lie on a line (drop the middle one)")
    inside = _cross2(np.roll(p, -1, axis=0) - p, -p)
    if not (inside > tol * scale).all():
        raise _error(
            f"{name}: must contain the window's position, (0, 0) in its coordinates, strictly "
            "inside (the path passes through it)"
        )
    return p


def unit_vector(v: ArrayLike, name: str) -> NDArray[np.float64]:
    """A unit direction: ``v`` as given when already unit (within :data:`UNIT_TOLERANCE`),
    else normalised by the core's rule; errors name ``name``.

    Example:
        >>> unit_vector([0, 3, 4], "normal").tolist()
        [0.0, 0.6, 0.8]
    """
    a = floats(v, name)
    if a.shape != (3,):
        raise _error(f"{name}: must have shape (3,), got {a.shape}")
    if np.isfinite(a).all() and abs(float(np.linalg.norm(a)) - 1) <= UNIT_TOLERANCE:
        return a.copy()
    return unit_directions(a, name)[0]


def default_up(normal: ArrayLike) -> NDArray[np.float64]:
    """World z projected into the wall's plane (world y when the wall is horizontal).

    Example:
        >>> default_up([1.0, 0, 0]).tolist()
        [0.0, 0.0, 1.0]
    """
    n = unit_vector(normal, "normal")
    z = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    up = z - (z @ n) * n
    return up / np.linalg.norm(up)


@dataclass(frozen=True, repr=False, eq=False)
class Window:
    """A convex hole in a wall; see the module notes for the coordinates.

    ``thickness`` is the wall's thickness along the normal and ``extent`` how far from
    ``position`` (in the wall's plane) the wall reaches at least. Validated on construction
    (:func:`check_outline`; ``up`` must not be parallel to the normal).

    Example:
        >>> w = Window.rectangle([0, 0, 0], [1, 0, 0], 0.4, 0.3)
        >>> w.faces()[0].round(6).tolist()
        [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
        >>> w.faces()[1].tolist()
        [0.2, 0.15, 0.2, 0.15]
        >>> w.narrowest[1], len(w.boxes())
        (0.3, 4)
        >>> w
        Window(rectangle 0.400 x 0.300, position=(0, 0, 0), normal=(+1.000, +0.000, +0.000))
    """

    position: NDArray[np.float64]
    normal: NDArray[np.float64]
    outline: NDArray[np.float64]
    up: NDArray[np.float64] | None = None
    thickness: float = 0.04
    extent: float = 0.5
    _axes: NDArray[np.float64] = field(init=False, compare=False)

    def __post_init__(self) -> None:
        position = floats(self.position, "position")
        if position.shape != (3,) or not np.isfinite(position).all():
            raise _error(f"position: must be 3 finite coordinates, got {position}")
        _coordinates(position, "position")
        n = unit_vector(self.normal, "normal")
        up = default_up(n) if self.up is None else unit_vector(self.up, "up")
        v = up - (up @ n) * n
        if np.linalg.norm(v) < 1e-6:
            raise _error("up: is parallel to the normal (it must lie in the wall's plane)")
        v /= np.linalg.norm(v)
        for name in ("thickness", "extent"):
            object.__setattr__(self, name, _size(getattr(self, name), name))
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "up", v)
        object.__setattr__(self, "outline", check_outline(self.outline))
        object.__setattr__(self, "_axes", np.array([np.cross(v, n), v]))

    def __repr__(self) -> str:
        p, n = self.position, self.normal
        return (f"Window({self.size()}, position=({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}), "
                f"normal=({n[0]:+.3f}, {n[1]:+.3f}, {n[2]:+.3f}))")  # fmt: skip

    @classmethod
    def rectangle(
        cls, position: ArrayLike, normal: ArrayLike, width: float, height: float, **kw
    ) -> Window:
        """A ``width`` (along u) by ``height`` (along up) rectangle centred on ``position``;
        both from :data:`MIN_LENGTH` to :data:`MAX_LENGTH`.

        Example:
            >>> Window.rectangle([0, 0, 0], [0, 1, 0], 0.5, 0.4).outline.shape
            (4, 2)
        """
        w, h = _size(width, "width") / 2, _size(height, "height") / 2
        return cls(position, normal, [[w, -h], [w, h], [-w, h], [-w, -h]], **kw)

    @property
    def axes(self) -> NDArray[np.float64]:
        """(2, 3) rows: the in-plane axes u and v (up) of the outline's coordinates."""
        return self._axes

    def vertices(self) -> NDArray[np.float64]:
        """(V, 3) world positions of the outline's vertices."""
        return self.position + self.outline @ self._axes

    def faces(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Unit outward face normals ``A`` (V, 3) and offsets ``b`` (V,): inside is
        ``A (y - position) <= b``."""
        p, q = self.outline, np.roll(self.outline, -1, axis=0)
        d = q - p
        e = np.stack([d[:, 1], -d[:, 0]], axis=1) / np.linalg.norm(d, axis=1, keepdims=True)
        return e @ self._axes, np.einsum("ij,ij->i", e, p)

    @property
    def narrowest(self) -> tuple[NDArray[np.float64], float]:
        """The most restrictive slab: the direction (3,) and width of the outline's smallest
        width (attained along an edge normal for a convex polygon)."""
        a, _ = self.faces()
        spans = self.vertices() @ a.T
        w = spans.max(axis=0) - spans.min(axis=0)
        k = int(np.argmin(w))
        return a[k], float(w[k])

    @property
    def width(self) -> float:
        """Width of the most restrictive slab (see :attr:`narrowest`)."""
        return self.narrowest[1]

    def size(self) -> str:
        """A short description: ``rectangle 0.40 x 0.30`` or ``5-gon, narrowest 0.31``."""
        o = self.outline
        if len(o) == 4:
            sides = np.linalg.norm(o - np.roll(o, -1, axis=0), axis=1)
            d = o - np.roll(o, -1, axis=0)
            if abs(d[0] @ d[1]) <= 1e-9 * sides[0] * sides[1] and np.allclose(sides[:2], sides[2:]):
                return f"rectangle {sides[1]:.3f} x {sides[0]:.3f}"
        return f"{len(o)}-gon, narrowest {self.width:.3f}"

    def boxes(self) -> tuple[tuple[NDArray, NDArray, NDArray], ...]:
        """The wall as solid boxes (centre, axes (3, 3) rows, half extents): one per edge,
        lying outside it. A point of the wall's plane within ``extent`` of the position and
        outside the outline is outside some edge ``i``, within ``extent + |m_i|`` of that
        edge's midpoint ``m_i`` both along and across it, so boxes of those half sizes cover
        the wall there and never the hole."""
        a, b = self.faces()
        p, q = self.outline, np.roll(self.outline, -1, axis=0)
        mid = (p + q) / 2
        out = []
        for k in range(len(p)):
            d = (q[k] - p[k]) / np.linalg.norm(q[k] - p[k])
            reach = self.extent + float(np.linalg.norm(mid[k]))
            centre = self.position + mid[k] @ self._axes + a[k] * reach / 2
            axes = np.array([self.normal, d @ self._axes, a[k]])
            out.append((centre, axes, np.array([self.thickness / 2, reach, reach / 2])))
        return tuple(out)

    def excess(self, positions: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Excess (...) and in-plane translation (..., 3) of configurations (..., n, 3)
        relative to the window's prism (positions taken relative to ``position``).

        Example:
            >>> w = Window.rectangle([0, 0, 0], [1, 0, 0], 0.4, 0.3)
            >>> e, t = w.excess([[0, 0.1, 0.2], [0, 0.3, 0.1]])
            >>> round(float(e), 12), t.round(12).tolist()
            (-0.1, [0.0, -0.2, -0.15])
        """
        x = floats(positions, "positions")
        if x.ndim < 2 or x.shape[-1] != 3:
            raise _error(f"positions: must have shape (..., n, 3), got {x.shape}")
        a, b = self.faces()
        flat = np.ascontiguousarray((x - self.position).reshape(-1, 3))
        out = _core.window_excess(flat, x.shape[-2], self.normal, np.ascontiguousarray(a), b)
        shape = x.shape[:-2]
        return out["excess"].reshape(shape), out["translation"].reshape(shape + (3,))


@dataclass(frozen=True, repr=False)
class WindowMorph(MorphResult):
    """:class:`~tensegrity_rs.morphing.MorphResult` for windows: ``excess`` (K,) of the
    final configuration (<= 0 when fitted), ``translation`` (K, 3) the in-plane
    translation (from the window's position) at which every node is inside, ``clearance``
    ``-2 excess`` and ``width`` the width along the window's narrowest direction."""

    excess: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))
    translation: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 3)))

    def _summary(self) -> dict[str, object]:
        return super()._summary() | {"excess": span(self.excess, "+.3g")}


def certify_windows(
    structure: Structure,
    proposals: ArrayLike,
    windows: list[Window] | tuple[Window, ...],
    *,
    fallbacks: ArrayLike | None = None,
    margin: float = DEFAULTS["morph"]["margin"],
    bounds: tuple[float, float] | None = None,
    max_iter: int = DEFAULTS["morph"]["max_iter"],
    threads: int | None = None,
) -> WindowMorph:
    """:func:`~tensegrity_rs.morphing.certify` for windows: the certificate is a path from
    nominal whose every step is valid and whose last step has every node inside the
    window's prism after ``translation``. The repair works on every face at once, aiming
    at an excess of ``-margin`` times the window's inradius. Body-frame positions are
    placed on the window's position; the robot keeps its orientation (no eq. 7 turn).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> w = Window.rectangle([0, 0, 0], [1, 0, 0], 0.42, 0.42)
        >>> out = certify_windows(s, s.rest_lengths[None], [w])
        >>> bool(out.fitted[0]), str(out.source[0]), bool(out.excess[0] <= 0)
        (True, 'repaired', True)
    """
    structure = structure_arg(structure)
    m = structure.num_members
    rest = np.atleast_2d(floats(proposals, "proposals"))
    if rest.ndim != 2 or rest.shape[1] != m:
        raise _error(f"proposals: must have shape (K, {m}), got {rest.shape}")
    windows = tuple(windows)
    if not all(isinstance(w, Window) for w in windows) or len(windows) != len(rest):
        raise _error(f"windows: need one Window per proposal ({len(rest)})")
    back = None if fallbacks is None else np.atleast_2d(floats(fallbacks, "fallbacks"))
    faces = [w.faces() for w in windows]
    normals = np.array([w.normal for w in windows]).reshape(-1, 3)
    # The core works with the window at the origin: positions are body-frame.
    out = _core.certify_windows(
        structure._core, rest, back, normals, [np.ascontiguousarray(a) for a, _ in faces],
        [b for _, b in faces], real(margin, "margin"), integer(max_iter, "max_iter"),
        _bounds(bounds), _threads(threads),
    )  # fmt: skip
    source, path = np.array(out.pop("source")), tuple(out.pop("path"))
    excess = out.pop("excess")
    directions = np.array([w.narrowest[0] for w in windows]).reshape(-1, 3)
    s = np.einsum("kni,ki->kn", out["positions"], directions)
    width = s.max(axis=1) - s.min(axis=1) if len(s) else np.empty(0)
    slack = _core.slack_flags(structure._core, out["rest_lengths"], out["positions"])
    return WindowMorph(clearance=-2 * excess, source=source, path=path, excess=excess,
                       width=width, slack=slack, **out)  # fmt: skip


def turned(window: Window, rotation: ArrayLike) -> Window:
    """The window as a robot turned by ``rotation`` (3, 3) sees it in its own body frame:
    the window turned by the inverse rotation about its position. Certifying the turned
    window certifies the robot turned rigidly (at nominal, before morphing) by
    ``rotation`` (orthogonal with determinant +1; a reflection is refused): its nodes
    ``rotation @ r_k + position + rotation @ translation`` lie in
    the original window, ``translation`` being the turned certificate's.

    Example:
        >>> w = Window.rectangle([0, 0, 0], [1, 0, 0], 0.5, 0.4)
        >>> quarter = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])  # z by 90 degrees
        >>> turned(w, quarter).normal.round(12).tolist()
        [0.0, -1.0, 0.0]
    """
    r = floats(rotation, "rotation")
    if r.shape != (3, 3) or not np.isfinite(r).all():
        raise _error(f"rotation: must be a (3, 3) rotation matrix, got shape {r.shape}")
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-9):
        raise _error("rotation: must be a (3, 3) rotation matrix (R R^T = I)")
    det = float(np.linalg.det(r))
    if det < 0:
        raise _error(
            f"rotation: has determinant {det:+.3g}, a reflection; a rotation has determinant +1"
        )
    back = r.T
    return Window(window.position, back @ window.normal, window.outline, back @ window.up,
                  window.thickness, window.extent)  # fmt: skip


def best_turn(positions: ArrayLike, window: Window, samples: int = 36) -> tuple[NDArray, float]:
    """The paper's eq. 7 for a window: the rotation (3, 3) of the configuration (n, 3)
    among candidates that leaves the least excess, and that excess (<= 0: the turned
    configuration passes, which is then certain; > 0 only says that no candidate passes).

    Candidates: no turn; the smallest turn of the configuration's narrowest direction
    (exact minimum width) onto the window's narrowest direction, followed by ``samples``
    rolls about that direction; and ``samples`` spins about the window's normal.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> w = Window.rectangle([0, 0, 0], [1, 0, 0], 0.6, 0.425)
        >>> r, e = best_turn(s.nominal_positions, w)
        >>> bool(w.excess(s.nominal_positions)[0] > 0), bool(e <= 0)
        (True, True)
    """
    from tensegrity_rs.openings import min_width_opening, rotation_about, rotation_between

    x = floats(positions, "positions")
    if x.ndim != 2 or x.shape[1] != 3:
        raise _error(f"positions: must have shape (n, 3), got {x.shape}")
    samples = integer(samples, "samples", 1)
    centred = x - x.mean(axis=0)

    a = window.narrowest[0]
    align = rotation_between(min_width_opening(centred)[0], a)
    angles = np.linspace(0, np.pi, samples, endpoint=False)
    candidates = np.array(
        [np.eye(3)]
        + [rotation_about(a, t) @ align for t in angles]
        + [rotation_about(window.normal, t) for t in angles + np.pi / samples]
    )
    shapes = np.einsum("cij,nj->cni", candidates, centred) + window.position
    excess, _ = window.excess(shapes)
    best = int(np.argmin(excess))
    return candidates[best], float(excess[best])


def slab_of(windows: list[Window] | tuple[Window, ...]) -> tuple[NDArray, NDArray]:
    """Directions (K, 3) and widths (K,) of the windows' most restrictive slabs: what a slab
    predictor is asked for a window's proposal.

    Example:
        >>> a, h = slab_of([Window.rectangle([0, 0, 0], [1, 0, 0], 0.5, 0.3)])
        >>> a.round(6).tolist(), h.tolist()
        ([[0.0, 0.0, 1.0]], [0.3])
    """
    pairs = [w.narrowest for w in windows]
    return np.array([p[0] for p in pairs]).reshape(-1, 3), np.array([p[1] for p in pairs])


def take(result: MorphResult, k: int) -> MorphResult:
    """Row ``k`` of a morph result as a one-row result of the same type.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> w = Window.rectangle([0, 0, 0], [1, 0, 0], 0.6, 0.6)
        >>> len(take(certify_windows(s, s.rest_lengths[None], [w]), 0).path)
        1
    """
    return type(result)(**{f.name: getattr(result, f.name)[k : k + 1] for f in fields(result)})


# The study: certified share on random windows of decreasing size ---------------------------
def random_outline(rng: np.random.Generator, polygon: bool) -> NDArray[np.float64]:
    """A random convex outline around the origin: a rectangle of aspect 1 to 1.6, or a
    polygon of 3 to 8 vertices on an ellipse of aspect 1 to 1.6 (origin inside)."""
    aspect = rng.uniform(1.0, 1.6)
    if not polygon:
        return np.array([[aspect, -1], [aspect, 1], [-aspect, 1], [-aspect, -1]], float)
    while True:
        count = int(rng.integers(3, 9))
        t = np.sort(rng.uniform(0, 2 * np.pi, count))
        gaps = np.diff(np.concatenate([t, [t[0] + 2 * np.pi]]))
        if gaps.max() < 0.9 * np.pi and gaps.min() > 0.05:
            return np.stack([aspect * np.cos(t), np.sin(t)], axis=1)


def passing_scale(structure: Structure, window: Window) -> float:
    """The scale of the window's outline at which the nominal shape just passes (excess 0),
    by bisection (the excess falls as the outline grows, since it contains the origin).

    Example:
        >>> import tensegrity_rs as tr
        >>> w = Window.rectangle([0, 0, 0], [1, 0, 0], 1.0, 1.0)
        >>> s = tr.six_bar()
        >>> round(passing_scale(s, w), 6) == round(max(tr.width(s.nominal_positions, a)
        ...     for a in ([0, 1.0, 0], [0, 0, 1.0])), 6)
        True
    """
    x = structure.nominal_positions + window.position

    def excess(scale: float) -> float:
        w = Window(window.position, window.normal, scale * window.outline, window.up)
        return float(w.excess(x)[0])

    lo, hi = 1e-3, 1.0
    while excess(hi) > 0:
        hi *= 2
    for _ in range(50):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if excess(mid) > 0 else (lo, mid)
    return hi


def window_study(
    structure: Structure,
    fractions: tuple[float, ...] = (1.0, 0.95, 0.9, 0.85, 0.8, 0.75, 0.7),
    count: int = 100,
    seed: int = 0,
    *,
    bounds: tuple[float, float] | None = None,
    threads: int | None = None,
) -> list[dict[str, object]]:
    """Certified share on random windows, each scaled to ``fraction`` of the size at which
    the nominal shape just passes it (translating, orientation kept). ``fractions`` is a
    sequence of positive numbers (a string such as ``"0.9"`` is refused, not iterated).

    ``count`` windows per fraction, half rectangles and half polygons
    (:func:`random_outline`), random normals and in-plane rotations. Each is certified
    from the nominal rest lengths (:func:`certify_windows`); for comparison the most
    restrictive slab alone is certified too (:func:`~tensegrity_rs.morphing.certify`), and
    ``slab_passes`` is the share whose slab certificate also passes the window. ``turned``
    is the share certified translating or after the rigid turn of :func:`best_turn`
    (certified against the :func:`turned` window). ``narrowest``
    is the windows' median narrowest width over the robot's exact nominal minimum width.

    Example:
        >>> import tensegrity_rs as tr
        >>> rows = window_study(tr.six_bar(), (0.9,), count=4)
        >>> rows[0]["windows"], rows[0]["certified"]
        (4, 1.0)
    """
    from tensegrity_rs.morphing import certify
    from tensegrity_rs.openings import min_width_opening

    if isinstance(fractions, str | bytes) or not isinstance(fractions, Iterable):
        raise _error(f"fractions: must be a sequence of numbers (e.g. (0.9,)), got {fractions!r}")
    count, seed = integer(count, "count", 1), integer(seed, "seed", 0, SEED_MAX)
    rng = np.random.default_rng(seed)
    nominal_min = float(min_width_opening(structure.nominal_positions)[1])
    rest = structure.rest_lengths
    rows = []
    for fraction in fractions:
        f = real(fraction, "fractions")
        if not (np.isfinite(f) and f > 0):
            raise _error(f"fractions: must be finite and > 0, got {fraction}")
        windows = []
        for k in range(count):
            n = rng.standard_normal(3)
            turn = rng.uniform(0, 2 * np.pi)
            rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
            shape = random_outline(rng, polygon=k % 2 == 1) @ rot.T
            probe = Window(np.zeros(3), n, shape)
            scale = f * passing_scale(structure, probe)
            windows.append(Window(np.zeros(3), n, scale * shape))
        proposals = np.tile(rest, (count, 1))
        out = certify_windows(structure, proposals, windows, bounds=bounds, threads=threads)
        # Eq. 7: turned first (the best candidate turn of the nominal shape), then morphed.
        facing = [turned(w, best_turn(structure.nominal_positions, w)[0]) for w in windows]
        turn = certify_windows(structure, proposals, facing, bounds=bounds, threads=threads)
        a, h = slab_of(windows)
        slab = certify(structure, proposals, a, h, bounds=bounds, threads=threads)
        slab_in = np.array([w.excess(x)[0] <= 0 for w, x in zip(windows, slab.positions)])
        polygon = np.arange(count) % 2 == 1
        rows.append(
            {
                "fraction": f,
                "windows": count,
                "narrowest": float(np.median(h)) / nominal_min,
                "certified": float(out.fitted.mean()),
                "rectangles": float(out.fitted[~polygon].mean()),
                "polygons": float(out.fitted[polygon].mean()) if polygon.any() else float("nan"),
                "turned": float((out.fitted | turn.fitted).mean()),
                "slab_certified": float(slab.fitted.mean()),
                "slab_passes": float((slab.fitted & slab_in).mean()),
                "median_steps": float(np.median([len(p) - 1 for p in out.path])),
            }
        )
    return rows


def study_table(rows: list[dict[str, object]]) -> str:
    """The rows of :func:`window_study` as a markdown table.

    Example:
        >>> print(study_table([{"fraction": 0.9, "windows": 2, "narrowest": 1.0,
        ...     "certified": 1.0, "rectangles": 1.0, "polygons": 1.0, "turned": 1.0,
        ...     "slab_certified": 1.0, "slab_passes": 0.5, "median_steps": 3.0}]).splitlines()[2])
        | 0.90 | 2 | 1.000 | 100.0% | 100.0% | 100.0% | 100.0% | 100.0% | 50.0% | 3 |
    """
    out = [
        "| size / passing size | windows | narrowest / nominal min width | certified "
        "| rectangles | polygons | with a turn (eq. 7) | slab alone certified "
        "| slab certificate passes window | median path steps |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['fraction']:.2f} | {r['windows']} | {r['narrowest']:.3f} "
            f"| {r['certified']:.1%} | {r['rectangles']:.1%} | {r['polygons']:.1%} "
            f"| {r['turned']:.1%} | {r['slab_certified']:.1%} | {r['slab_passes']:.1%} "
            f"| {r['median_steps']:.0f} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> str:
    """``python -m tensegrity_rs.windows [--count N] [--seed S] [--spread X] [--fractions
    F,F,...] [--structure SPEC]``: prints (and returns) the table of :func:`window_study`
    for the six-bar or ``--structure``, in the actuator range of ``--spread``.

    Example:
        >>> table = main(["--count", "2", "--fractions", "0.9"])  # doctest: +ELLIPSIS
        | size / passing size | ...
        >>> len(table.splitlines())
        3
    """
    from tensegrity_rs.cli import _structure
    from tensegrity_rs.morphing import actuator_bounds

    parser = argparse.ArgumentParser(prog="python -m tensegrity_rs.windows",
                                     description=window_study.__doc__)  # fmt: skip
    parser.add_argument("--structure", default="six-bar")
    parser.add_argument("--count", type=int, default=100, help="windows per size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--spread", type=float, default=None, help="actuator range spread")
    parser.add_argument("--fractions", default="1.0,0.95,0.9,0.85,0.8,0.75,0.7")
    args = parser.parse_args(argv)
    structure = _structure(args.structure)
    fractions = tuple(float(f) for f in args.fractions.split(","))
    bounds = actuator_bounds(structure, args.spread)
    table = study_table(window_study(structure, fractions, args.count, args.seed, bounds=bounds))
    print(table)
    return table


if __name__ == "__main__":
    main()
