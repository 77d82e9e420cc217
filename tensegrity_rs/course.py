"""Obstacle course: plate pairs and windows along a path, certified configurations,
quasi-static transitions.

A plate pair is an opening: two parallel plates with unit normal ``a`` and a gap ``h`` centred
at a point of the path. A window (:class:`~tensegrity_rs.windows.Window`) is a convex hole
in a wall crossed by the path; it is certified against all of its faces at once, from the
proposal for its most restrictive slab. The robot keeps its body-frame orientation (it
translates), takes a
certified configuration for every opening, and between openings morphs quasi-statically:
the actuated rest lengths are interpolated in small steps, each solved warm-started from the
last, checked stable and continuous (a step that moves the nodes far more than its neighbours,
or a path that ends away from the certified shape, is a jump to another equilibrium branch;
then the route through the nominal rest lengths is tried, which from nominal replays the
certificate's own path, and a failure is reported).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import SEED_MAX, floats, integer
from tensegrity_rs._summary import Summary, share, span
from tensegrity_rs.equilibrium import solve_equilibrium
from tensegrity_rs.morphing import MorphResult, Proposer, certify
from tensegrity_rs.openings import unit_directions, width
from tensegrity_rs.structure import Structure
from tensegrity_rs.windows import Window, certify_windows, slab_of, take

# The generated scenes in units of the robot's nominal diameter d (its largest width over
# all directions, the largest distance between two nodes): openings SPACING d apart (room to
# morph between plates), square plates of side PLATE_SIZE d and thickness PLATE_THICKNESS d.
# For the six-bar (d = 0.546) that is 2.59 apart, plates 0.98 wide and 0.041 thick.
SPACING = 4.75
PLATE_SIZE = 1.8
PLATE_THICKNESS = 0.075


@dataclass(frozen=True)
class Opening:
    """One plate pair: gap centre ``position`` (3,), plate normal ``normal`` (3,), gap
    ``width``; ``plate_size`` and ``plate_thickness`` override the course's."""

    position: NDArray[np.float64]
    normal: NDArray[np.float64]
    width: float
    plate_size: float | None = None
    plate_thickness: float | None = None

    @property
    def narrowest(self) -> tuple[NDArray[np.float64], float]:
        """The slab to fit: the normal and the gap (as :attr:`Window.narrowest`)."""
        return self.normal, self.width

    def size(self) -> str:
        """A short description, ``gap 0.432``."""
        return f"gap {self.width:.3f}"


Obstacle = Opening | Window
"""What a course is made of: plate pairs and windows."""


def check_on_path(waypoints: NDArray[np.float64], obstacles: Sequence[Obstacle]) -> None:
    """Every obstacle on the path of ``waypoints``, after its start, before its end, in
    order; windows crossed by the path. Errors name the obstacle's field, as in a course
    file (``obstacles[k].position``).

    Example:
        >>> gap = Opening(np.zeros(3), np.array([1.0, 0, 0]), 0.4)
        >>> check_on_path(np.array([[-1.0, 0, 0], [1, 0, 0]]), [gap])  # on it: fine
        >>> try:
        ...     check_on_path(np.array([[-1.0, 5, 0], [1, 5, 0]]), [gap])
        ... except _core.TensegrityInputError as e:
        ...     print(e)
        obstacles[0].position: is 5 from the path (an obstacle must lie on it)
    """
    seg = np.diff(waypoints, axis=0)
    length = np.linalg.norm(seg, axis=1)
    total = float(length.sum())
    tol = 1e-9 * max(total, float(np.abs(waypoints).max()), 1.0)
    before = np.concatenate([[0.0], np.cumsum(length)])
    last = -np.inf
    for k, o in enumerate(obstacles):
        where = f"obstacles[{k}].position"
        rel = o.position - waypoints[:-1]
        t = np.einsum("ij,ij->i", rel, seg) / length**2
        foot = waypoints[:-1] + np.clip(t, 0, 1)[:, None] * seg
        gap = np.linalg.norm(foot - o.position, axis=1)
        j = int(np.argmin(gap))
        # Behind the start / beyond the end: on the first / last segment's line outside it.
        line = np.linalg.norm(rel - t[:, None] * seg, axis=1)
        if t[0] <= 0 and line[0] <= tol and gap[j] >= gap[0] - tol:
            raise _field_error(where, "lies behind the start of the path (or on it)")
        if t[-1] >= 1 and line[-1] <= tol and gap[j] >= gap[-1] - tol:
            raise _field_error(where, "lies beyond the end of the path (or on it)")
        if gap[j] > tol:
            raise _field_error(where, f"is {gap[j]:.4g} from the path (an obstacle must lie on it)")
        s = before[j] + np.clip(t[j], 0, 1) * length[j]
        if s <= last + tol:
            raise _field_error(where, f"is met before obstacles[{k - 1}] along the path (list "
                          "obstacles in the order the path meets them)")  # fmt: skip
        last = s
        if isinstance(o, Window):
            tangent = seg[j] / length[j]
            at_vertex = t[j] >= 1 - 1e-12 and j + 1 < len(seg)
            if at_vertex:
                tangent = tangent + seg[j + 1] / length[j + 1]
            if abs(o.normal @ tangent) <= 1e-6 * np.linalg.norm(tangent):
                raise _field_error(f"obstacles[{k}].normal", "the path runs along the window's "
                              "wall instead of crossing it")  # fmt: skip


def _field_error(where: str, problem: str) -> _core.TensegrityInputError:
    return _core.TensegrityInputError(f"{where}: {problem}")


@dataclass(frozen=True)
class Course:
    """Obstacles (plate pairs and windows) in the order the robot meets them, with the
    path's start and end points; ``waypoints`` (P, 3), when given, is the whole path (a
    course file's), otherwise it runs from the start through every obstacle to the end.

    ``plate_size`` is the side of each square plate and ``plate_thickness`` its thickness.
    Validation: at least one obstacle, a path of at least two distinct points, finite
    positive widths, unit-normalisable normals, and no two obstacles whose solids intersect;
    with ``waypoints``, ``start`` and ``end`` are its first and last points and every
    obstacle lies on it in order (:func:`check_on_path`).

    Example:
        >>> c = Course.from_arrays([[0, 0, 0], [2, 0, 0]], [[0, 0, 1], [0, 1, 0]], [0.4, 0.45])
        >>> len(c.openings), c.path.shape
        (2, (4, 3))
    """

    openings: tuple[Obstacle, ...]
    start: NDArray[np.float64]
    end: NDArray[np.float64]
    name: str = "course"
    plate_size: float = 1.0
    plate_thickness: float = 0.04
    waypoints: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if not self.openings:
            raise _core.TensegrityInputError("openings: a course needs at least one opening")
        for k, o in enumerate(self.openings):
            if not isinstance(o, (Opening, Window)):
                raise _core.TensegrityInputError(
                    f"openings: obstacle {k} is a {type(o).__name__}, not an Opening or Window"
                )
            if isinstance(o, Opening) and not (np.isfinite(o.width) and o.width > 0):
                raise _core.TensegrityInputError(
                    f"widths: opening {k} has width {o.width} (must be finite and > 0)"
                )
        path = self.path
        if len(np.unique(path.round(12), axis=0)) < 2:
            raise _core.TensegrityInputError("positions: the path needs two distinct points")
        if not np.isfinite(path).all():
            raise _core.TensegrityInputError("positions: must be finite")
        if self.waypoints is not None:
            ends = (np.asarray(self.start, float), np.asarray(self.end, float))
            if not (np.array_equal(ends[0], path[0]) and np.array_equal(ends[1], path[-1])):
                raise _core.TensegrityInputError(
                    "start/end: must be the first and last of the waypoints"
                )
            if (np.linalg.norm(np.diff(path, axis=0), axis=1) == 0).any():
                raise _core.TensegrityInputError(
                    "waypoints: repeat a point in a row (every segment needs a length)"
                )
            check_on_path(path, self.openings)
        owned = [(k, box) for k in range(len(self.openings)) for box in self.plates(k)]
        for i in range(len(owned)):
            for j in range(i + 1, len(owned)):
                (p, first), (q, second) = owned[i], owned[j]
                if p != q and boxes_intersect(first, second):
                    raise _core.TensegrityInputError(
                        f"openings: the plates of openings {p} and {q} intersect"
                    )

    @classmethod
    def from_arrays(
        cls,
        positions: ArrayLike,
        normals: ArrayLike,
        widths: ArrayLike,
        *,
        name: str = "course",
        lead: float = 2.6,
        **plates: float,
    ) -> Course:
        """A course from (K, 3) gap centres, (K, 3) normals and (K,) widths.

        The path starts ``lead`` before the first opening and ends ``lead`` after the last,
        along the first and last segments (along x for a single opening).
        """
        p = np.atleast_2d(floats(positions, "positions"))
        a = unit_directions(normals, "normals")
        h = np.atleast_1d(floats(widths, "widths"))
        if not (p.shape == a.shape and p.shape[1:] == (3,) and h.shape == (len(p),)):
            raise _core.TensegrityInputError(
                f"positions/normals/widths: need (K, 3), (K, 3), (K,); got {p.shape}, "
                f"{a.shape}, {h.shape}"
            )
        first = p[1] - p[0] if len(p) > 1 else np.array([1.0, 0.0, 0.0])
        last = p[-1] - p[-2] if len(p) > 1 else np.array([1.0, 0.0, 0.0])
        unit = lambda v: v / max(np.linalg.norm(v), 1e-300)  # noqa: E731
        openings = tuple(Opening(p[k], a[k], float(h[k])) for k in range(len(p)))
        return cls(openings, p[0] - lead * unit(first), p[-1] + lead * unit(last), name, **plates)

    @property
    def path(self) -> NDArray[np.float64]:
        """The path's points: ``waypoints`` when given, else (K + 2, 3): start, every
        obstacle's centre, end."""
        if self.waypoints is not None:
            return np.asarray(self.waypoints, dtype=float)
        return np.vstack([self.start, [o.position for o in self.openings], self.end])

    def arc(self, point: NDArray[np.float64]) -> tuple[float, float]:
        """``(s, d)``: arc length along the path of the point nearest ``point``, and the
        distance to it (0 for a point on the path)."""
        p = self.path
        seg = np.diff(p, axis=0)
        length = np.einsum("ij,ij->i", seg, seg)
        t = np.clip(np.einsum("ij,ij->i", point - p[:-1], seg) / np.maximum(length, 1e-300), 0, 1)
        gap = np.linalg.norm(p[:-1] + t[:, None] * seg - point, axis=1)
        j = int(np.argmin(gap))
        before = np.concatenate([[0.0], np.cumsum(np.sqrt(length))])[j]
        return float(before + t[j] * np.sqrt(length[j])), float(gap[j])

    def tangent(self, k: int) -> NDArray[np.float64]:
        """Unit travel direction through opening k (the path's mean direction there)."""
        p = self.path
        if self.waypoints is None:
            t = p[k + 2] - p[k]
            return t / np.linalg.norm(t)
        s, _ = self.arc(self.openings[k].position)
        ds = 1e-6 * float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        t = self._at(s + ds) - self._at(s - ds)
        return t / np.linalg.norm(t)

    def _at(self, s: float) -> NDArray[np.float64]:
        """The point at arc length ``s`` (clamped to the path)."""
        p = self.path
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        return np.array([np.interp(s, arc, p[:, ax]) for ax in range(3)])

    def between(self, k: int | None, j: int | None) -> NDArray[np.float64]:
        """(P, 3) waypoints strictly between obstacle k (None: the start) and obstacle j
        (None: the end) along the path: where the robot travels between them."""
        if self.waypoints is None:
            return np.empty((0, 3))
        p = self.path
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        lo = 0.0 if k is None else self.arc(self.openings[k].position)[0]
        hi = arc[-1] if j is None else self.arc(self.openings[j].position)[0]
        tol = 1e-9 * max(arc[-1], 1.0)
        return p[(arc > lo + tol) & (arc < hi - tol)]

    def plates(self, k: int) -> tuple[tuple[NDArray, NDArray, NDArray], ...]:
        """The solid boxes of obstacle k (centre, axes (3, 3) rows, half extents): the two
        plates of a plate pair, one box per edge of a window's wall (:meth:`Window.boxes`)."""
        o = self.openings[k]
        if isinstance(o, Window):
            return o.boxes()
        a = o.normal
        u = self.passage_axis(k)[0]
        axes = np.array([a, u, np.cross(a, u)])
        size = self.plate_size if o.plate_size is None else o.plate_size
        thick = self.plate_thickness if o.plate_thickness is None else o.plate_thickness
        half = np.array([thick / 2, size / 2, size / 2])
        offset = (o.width + thick) / 2
        return tuple((o.position + sign * offset * a, axes, half) for sign in (-1.0, 1.0))

    def passage_axis(self, k: int) -> tuple[NDArray[np.float64], float]:
        """The direction the robot moves through obstacle k without changing its shape,
        and how far the obstacle reaches along it from its centre: a plate pair's travel
        direction within its plates (half the plate size), a window's normal pointing along
        the path (half the wall's thickness)."""
        o = self.openings[k]
        t = self.tangent(k)
        if isinstance(o, Window):
            return (o.normal if o.normal @ t >= 0 else -o.normal), o.thickness / 2
        a = o.normal
        u = t - (t @ a) * a
        if np.linalg.norm(u) < 1e-9:  # travel along the normal: any in-plane axis
            u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        size = self.plate_size if o.plate_size is None else o.plate_size
        return u / np.linalg.norm(u), size / 2


def boxes_intersect(first: tuple, second: tuple) -> bool:
    """Exact overlap test of two oriented boxes by the separating axis theorem.

    Example:
        >>> b = (np.zeros(3), np.eye(3), np.ones(3))
        >>> boxes_intersect(b, (np.array([1.5, 0, 0]), np.eye(3), np.ones(3)))
        True
        >>> boxes_intersect(b, (np.array([2.5, 0, 0]), np.eye(3), np.ones(3)))
        False
    """
    (c1, a1, h1), (c2, a2, h2) = first, second
    d = c2 - c1
    candidates = list(a1) + list(a2)
    candidates += [np.cross(u, v) for u in a1 for v in a2]
    for axis in candidates:
        norm = np.linalg.norm(axis)
        if norm < 1e-12:
            continue
        axis = axis / norm
        r1 = np.sum(h1 * np.abs(a1 @ axis))
        r2 = np.sum(h2 * np.abs(a2 @ axis))
        if abs(d @ axis) > r1 + r2:
            return False
    return True


def points_in_box(points: NDArray[np.float64], box: tuple) -> NDArray[np.bool_]:
    """Which of the (P, 3) points lie strictly inside an oriented box."""
    centre, axes, half = box
    local = (points - centre) @ axes.T
    return (np.abs(local) < half).all(axis=1)


@dataclass(frozen=True, repr=False)
class Transition(Summary):
    """Quasi-static morph between two configurations: every step solved warm-started.

    ``stable`` per step: converged and stable; ``valid``: also every cable taut and no two
    rods closer than ``2 rod_radius`` (the rules a certificate's steps obey)."""

    rest_lengths: NDArray[np.float64]
    positions: NDArray[np.float64]
    stable: NDArray[np.bool_]
    valid: NDArray[np.bool_]
    route: str
    continuous: bool
    max_step: float

    @property
    def steps(self) -> int:
        return len(self.rest_lengths) - 1

    def _summary(self) -> dict[str, object]:
        return {
            "route": self.route,
            "steps": self.steps,
            "continuous": self.continuous,
            "stable": share(self.stable),
            "valid": share(self.valid),
            "max_step": f"{self.max_step:.3g}",
        }


def morph_path(
    structure: Structure,
    rest_from: ArrayLike,
    x_from: ArrayLike,
    rest_to: ArrayLike,
    x_to: ArrayLike,
    steps: int = 20,
    *,
    jump_ratio: float = 8.0,
    path: ArrayLike | None = None,
) -> Transition:
    """Interpolates rest lengths in ``steps`` steps, solving each warm-started from the last.

    The path is continuous when every step converged, is stable and valid (cables taut,
    rods clear), no interpolated step
    moved the nodes more than ``jump_ratio`` times the median one, and the path ends on the
    certified shape ``x_to``. Otherwise the route through the nominal rest lengths is tried:
    interpolated to nominal, then, when ``path`` (the certificate of ``rest_to``, (K, m) from
    nominal, see :class:`~tensegrity_rs.morphing.MorphResult`) is given, its steps replayed
    as certified (not interpolated, so not jump-checked); without it, interpolated on to
    ``rest_to``. The result says which route was taken and whether it is continuous.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> to = s.full_rest_lengths(np.full(24, 0.27))
        >>> x_to = tr.solve_equilibrium(s, to).positions
        >>> t = morph_path(s, s.rest_lengths, s.nominal_positions, to, x_to, steps=10)
        >>> t.continuous, t.route, t.steps
        (True, 'direct', 10)
    """
    steps = integer(steps, "steps", 1)
    a, b = floats(rest_from, "rest_from"), floats(rest_to, "rest_to")
    x0, x1 = floats(x_from, "x_from"), floats(x_to, "x_to")
    nominal = structure.rest_lengths
    none = np.empty((0, len(b)))
    via_nominal = ([a, nominal, b], none)
    if path is not None:
        certified = np.atleast_2d(floats(path, "path"))
        if certified.shape[1:] != b.shape or not (
            np.array_equal(certified[0], nominal) and np.array_equal(certified[-1], b)
        ):
            raise _core.TensegrityInputError(
                "path: must be (K, m) rest lengths from the nominal ones to rest_to"
            )
        via_nominal = ([a, nominal], certified[1:])
    routes = {"direct": ([a, b], none), "via_nominal": via_nominal}
    first = None
    for route, (waypoints, replayed) in routes.items():
        t = _interpolate(structure, waypoints, replayed, x0, steps, route, x1, jump_ratio)
        if t.continuous:
            return t
        first = first or t
    return first


def _interpolate(
    structure, waypoints, replayed, x_from, steps, route, x_to, jump_ratio
) -> Transition:
    """Interpolates between ``waypoints``, then appends the ``replayed`` steps as they are."""
    rests = [waypoints[0]]
    for p, q in zip(waypoints[:-1], waypoints[1:]):
        t = np.linspace(0, 1, steps + 1)[1:, None]
        rests.extend((1 - t) * p + t * q)
    interpolated = len(rests) - 1
    rests = np.array([*rests, *replayed])
    positions, stable, taut = [np.asarray(x_from)], [True], [True]
    for rest in rests[1:]:
        eq = solve_equilibrium(structure, rest, positions[-1])
        positions.append(eq.positions)
        stable.append(bool(eq.converged and eq.stable))
        taut.append(not eq.slack.any())
    positions, stable = np.array(positions), np.array(stable)
    clear = _core.min_rod_distance(structure._core, positions, None) >= 2 * structure.rod_radius
    valid = stable & np.array(taut) & clear
    valid[0] = True  # the start is the previous certified configuration
    moves = np.abs(np.diff(positions, axis=0)).max(axis=(1, 2))
    checked = moves[:interpolated]
    typical = max(float(np.median(checked)), 1e-12)
    ends_right = np.abs(positions[-1] - x_to).max() < 1e-6
    continuous = bool(valid.all() and checked.max() <= jump_ratio * typical and ends_right)
    return Transition(rests, positions, stable, valid, route, continuous, float(moves.max()))


@dataclass(frozen=True, repr=False)
class OpeningResult(Summary):
    """Per opening: the configuration taken, its clearance, and the transition into it."""

    index: int
    morph: MorphResult
    transition: Transition
    placement: NDArray[np.float64]
    collisions: int

    @property
    def fitted(self) -> bool:
        return bool(self.morph.fitted[0])

    @property
    def clearance(self) -> float:
        return float(self.morph.clearance[0])

    def _summary(self) -> dict[str, object]:
        return {
            "index": self.index,
            "fitted": self.fitted,
            "robot_width": f"{self.morph.width[0]:.4f}",
            "clearance": f"{self.clearance:+.4f}",
            "source": str(self.morph.source[0]),
            "route": self.transition.route,
            "steps": self.transition.steps,
            "continuous": self.transition.continuous,
            "collisions": self.collisions,
        }


@dataclass(frozen=True, repr=False)
class CourseResult(Summary):
    """The whole run: per-opening results and the world-frame frames for animation."""

    course: Course
    structure: Structure
    openings: list[OpeningResult]
    frames: NDArray[np.float64] = field(repr=False)

    @property
    def passed(self) -> bool:
        return all(
            o.fitted and o.transition.continuous and o.collisions == 0 for o in self.openings
        )

    def _summary(self) -> dict[str, object]:
        runs = self.openings
        return {
            "course": repr(self.course.name),
            "passed": self.passed,
            "openings": len(runs),
            "fitted": share([r.fitted for r in runs]),
            "continuous": share([r.transition.continuous for r in runs]),
            "collisions": sum(r.collisions for r in runs),
            "clearance": span([r.clearance for r in runs], "+.3g"),
            "frames": len(self.frames),
        }

    def _details(self) -> list[dict[str, object]]:
        sizes = [self.course.openings[r.index].size() for r in self.openings]
        return [{"obstacle": h, **r._summary()} for h, r in zip(sizes, self.openings)]

    def table(self) -> str:
        """A markdown table, one row per obstacle: its type and size, and its certificate
        (source, the robot's width along the narrowest direction, clearance: ``h - width``
        for plates, twice the least depth of a node inside the window's faces for a window
        (the smaller slab's ``h - width`` for a rectangle), the certificate's path steps),
        then the transition into it."""
        rows = [
            "| obstacle | type | normal | size | robot width | clearance | source "
            "| certificate steps | route | steps | continuous | collisions |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in self.openings:
            o = self.course.openings[r.index]
            kind = "window" if isinstance(o, Window) else "plates"
            rows.append(
                f"| {r.index} | {kind} | ({o.normal[0]:+.2f}, {o.normal[1]:+.2f}, "
                f"{o.normal[2]:+.2f}) | {o.size()} | {r.morph.width[0]:.4f} "
                f"| {r.clearance:+.4f} | {r.morph.source[0]} | {len(r.morph.path[0]) - 1} "
                f"| {r.transition.route} | {r.transition.steps} | {r.transition.continuous} "
                f"| {r.collisions} |"
            )
        return "\n".join(rows)


def nominal_proposer(structure: Structure) -> Proposer:
    """Proposes the nominal rest lengths for every opening (certification repairs them)."""
    return lambda a, h: np.tile(structure.rest_lengths, (len(h), 1))


def run_course(
    structure: Structure,
    course: Course,
    proposer: Proposer | None = None,
    *,
    fallbacks: Proposer | None = None,
    steps: int = 20,
    bounds: tuple[float, float] | None = None,
    frames_per_segment: int = 24,
) -> CourseResult:
    """Runs the robot through ``course``: certify every opening, then morph between them.

    ``proposer(directions, widths)`` gives full rest lengths (K, m) for the openings (a
    predictor, say); ``fallbacks`` likewise (e.g. nearest fitting pool configurations).
    A window is asked for by its most restrictive slab (:attr:`Window.narrowest`) and
    certified against the whole window (:func:`~tensegrity_rs.windows.certify_windows`),
    then placed at the certificate's translation. Openings nothing can fit are reported
    (``fitted`` False) and the rest of the course is still computed. Every frame of the
    animation is checked against every plate and wall.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> c = preset_course(s, "slots")
        >>> result = run_course(s, c, steps=5, frames_per_segment=4)
        >>> result.passed
        True
    """
    proposer = proposer or nominal_proposer(structure)
    steps = integer(steps, "steps", 1)
    frames_per_segment = integer(frames_per_segment, "frames_per_segment", 1)
    a, h = slab_of(course.openings)
    proposals = np.atleast_2d(floats(proposer(a, h), "proposer"))
    backs = None if fallbacks is None else np.atleast_2d(floats(fallbacks(a, h), "fallbacks"))
    morphs = _certify_obstacles(structure, course, proposals, backs, bounds)
    rest, x = structure.rest_lengths, structure.nominal_positions
    results, frames = [], []
    place_prev = course.start - x.mean(axis=0)
    for k, o in enumerate(course.openings):
        one = morphs[k]
        x_to = one.positions[0]
        transition = morph_path(
            structure, rest, x, one.rest_lengths[0], x_to, steps, path=one.path[0]
        )
        if isinstance(o, Window):  # the certificate's in-plane translation
            place = o.position + one.translation[0] - o.normal * (x_to.mean(axis=0) @ o.normal)
        else:
            s = x_to @ o.normal
            place = o.position - o.normal * (s.max() + s.min()) / 2
        leave = k - 1 if k else None
        segment = _travel(course, place_prev, place, transition.positions, frames_per_segment,
                          leave, k)  # fmt: skip
        frames.extend(segment)
        collisions = sum(_collides(structure, course, f) for f in [*segment, x_to + place])
        results.append(OpeningResult(k, one, transition, place, collisions))
        rest, x, place_prev = one.rest_lengths[0], x_to, place
    end = course.end - x.mean(axis=0)
    last = len(course.openings) - 1
    frames.extend(_travel(course, place_prev, end, x[None], frames_per_segment, last))
    return CourseResult(course, structure, results, np.array(frames))


def _certify_obstacles(structure, course, proposals, backs, bounds) -> list[MorphResult]:
    """One-row certificates of every obstacle: plate pairs by their slab, windows whole."""
    is_window = np.array([isinstance(o, Window) for o in course.openings])
    out: list[MorphResult | None] = [None] * len(course.openings)
    pick = lambda rows, keep: None if rows is None else rows[keep]  # noqa: E731
    slabs, windows = np.flatnonzero(~is_window), np.flatnonzero(is_window)
    if len(slabs):
        a = np.array([course.openings[k].normal for k in slabs])
        h = np.array([course.openings[k].width for k in slabs])
        got = certify(structure, proposals[slabs], a, h, fallbacks=pick(backs, slabs),
                      bounds=bounds)  # fmt: skip
        for row, k in enumerate(slabs):
            out[k] = take(got, row)
    if len(windows):
        ws = [course.openings[k] for k in windows]
        got = certify_windows(structure, proposals[windows], ws,
                              fallbacks=pick(backs, windows), bounds=bounds)  # fmt: skip
        for row, k in enumerate(windows):
            out[k] = take(got, row)
    return out  # type: ignore[return-value]


def _travel(course, p0, p1, shapes, count, leave=None, enter=None):
    """World frames from placement p0 to p1: leave obstacle ``leave`` (None: the start)
    straight along its passage axis holding the old shape until clear of it, follow the
    path's waypoints between the two, morphing through ``shapes`` on the way, then enter
    obstacle ``enter`` (None: the end) straight along its passage axis holding the new one.
    The passage axis of a plate pair is the travel direction projected onto its plates, so
    a robot whose placements differ across the gaps (an elongated one) does not cut through
    a plate on the diagonal between them; that of a window is its normal.
    """
    points = _waypoints(course, p0, p1, shapes, leave, enter)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    last = len(points) - 2
    out = []
    for t in np.linspace(0, arc[-1], count, endpoint=False):
        leg = min(int(np.searchsorted(arc, t, side="right")) - 1, last)
        f = (t - arc[leg]) / max(arc[leg + 1] - arc[leg], 1e-12)
        m = np.clip((t - arc[1]) / max(arc[last] - arc[1], 1e-12), 0, 1)
        shape = shapes[int(round(m * (len(shapes) - 1)))]
        out.append(shape + (1 - f) * points[leg] + f * points[leg + 1])
    return out


def _waypoints(course, p0, p1, shapes, leave=None, enter=None) -> NDArray[np.float64]:
    """The placements of :func:`_travel`'s legs: p0, clear of obstacle ``leave`` along its
    passage axis, the path's waypoints between the two, in front of obstacle ``enter``, p1
    (the MuJoCo replay follows them too)."""
    radius = np.linalg.norm(shapes, axis=-1).max()
    a, b = p0, p1
    if leave is not None:
        axis, half = course.passage_axis(leave)
        a = p0 + (half + radius) * axis
    if enter is not None:
        axis, half = course.passage_axis(enter)
        b = p1 - (half + radius) * axis
    return np.array([p0, a, *course.between(leave, enter), b, p1])


def _collides(structure: Structure, course: Course, world: NDArray[np.float64]) -> int:
    """1 when a node or a point along a member of the world-frame shape is inside a plate."""
    t = np.linspace(0, 1, 7)[:, None, None]
    i, j = structure.members[:, 0], structure.members[:, 1]
    points = ((1 - t) * world[i] + t * world[j]).reshape(-1, 3)
    return int(any(points_in_box(points, box).any() for k in range(len(course.openings))
                   for box in course.plates(k)))  # fmt: skip


def nominal_diameter(structure: Structure) -> float:
    """The robot's size: the largest width of its nominal configuration over all directions,
    which is the largest distance between two of its nodes (the scenes scale with it).

    Example:
        >>> import tensegrity_rs as tr
        >>> round(nominal_diameter(tr.six_bar()), 4)
        0.5456
    """
    x = structure.nominal_positions
    return float(np.linalg.norm(x[:, None] - x[None], axis=-1).max())


def _scene(structure: Structure, normals: NDArray, fractions: NDArray, name: str) -> Course:
    """Openings along x, ``SPACING`` diameters apart, widths ``fractions`` of the nominal
    width along each normal, plates sized by the robot's nominal diameter."""
    d = nominal_diameter(structure)
    h = fractions * width(structure.nominal_positions, normals)
    positions = [[SPACING * d * k, 0.0, 0.0] for k in range(len(normals))]
    plates = {"plate_size": PLATE_SIZE * d, "plate_thickness": PLATE_THICKNESS * d}
    return Course.from_arrays(positions, normals, h, name=name, lead=SPACING * d, **plates)


def _windows_scene(structure: Structure) -> Course:
    """A low gap, then a rectangular window and a hexagonal one in walls across x, each
    at 0.9 of the size at which the nominal shape just passes it (translating)."""
    from tensegrity_rs.windows import passing_scale

    d = nominal_diameter(structure)
    wall = {"thickness": PLATE_THICKNESS * d, "extent": PLATE_SIZE * d / 2}
    x = structure.nominal_positions
    low = Opening(np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.92 * width(x, [0.0, 0.0, 1.0]))
    t = np.linspace(0, 2 * np.pi, 6, endpoint=False) + np.pi / 6
    shapes = [np.array([[1.2, -1], [1.2, 1], [-1.2, 1], [-1.2, -1]]),
              np.stack([1.1 * np.cos(t), np.sin(t)], axis=1)]  # fmt: skip
    obstacles: list[Obstacle] = [low]
    for k, shape in enumerate(shapes, start=1):
        centre = np.array([SPACING * d * k, 0.0, 0.0])
        probe = Window(centre, [1.0, 0.0, 0.0], shape, **wall)
        scale = 0.9 * passing_scale(structure, probe)
        obstacles.append(Window(centre, [1.0, 0.0, 0.0], scale * shape, **wall))
    lead = SPACING * d * np.array([1.0, 0.0, 0.0])
    return Course(tuple(obstacles), -lead, obstacles[-1].position + lead, "windows",
                  plate_size=PLATE_SIZE * d, plate_thickness=PLATE_THICKNESS * d)  # fmt: skip


def preset_course(structure: Structure, name: str = "slots") -> Course:
    """Named scenes: ``slots`` (a low gap, a vertical slot, a slanted slot, a tight low gap)
    and ``windows`` (a low gap, a rectangular window, a hexagonal window).

    Widths are fractions of the robot's nominal width along each normal (windows: 0.9 of
    the size at which the nominal shape just passes), and distances and plates multiples
    of its nominal diameter (:data:`SPACING`, :data:`PLATE_SIZE`), so the scene adapts to
    the structure.

    Example:
        >>> import tensegrity_rs as tr
        >>> [round(o.width, 3) for o in preset_course(tr.six_bar()).openings]
        [0.432, 0.395, 0.488, 0.418]
        >>> [o.size() for o in preset_course(tr.six_bar(), "windows").openings]
        ['gap 0.432', 'rectangle 0.507 x 0.423', '6-gon, narrowest 0.481']
    """
    if name == "windows":
        return _windows_scene(structure)
    scenes = {
        "slots": (
            [[0, 0, 1], [0, 1, 0], [0, 1, 1], [0, 0.3, 1]],
            [0.92, 0.85, 0.9, 0.83],
        ),
    }
    if name not in scenes:
        known = sorted([*scenes, "windows"])
        raise _core.TensegrityInputError(f"name: unknown scene {name!r}; known: {known}")
    normals, fractions = scenes[name]
    return _scene(structure, unit_directions(normals), np.array(fractions), name)


def random_course(
    structure: Structure,
    count: int = 6,
    seed: int = 0,
    fraction: tuple[float, float] = (0.82, 0.97),
    *,
    narrowest: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
) -> Course:
    """Openings along x, normals at random angles about the path (perpendicular to it, so the
    robot travels within each gap), widths a random fraction of the robot's nominal width;
    distances and plates as in :func:`preset_course`.

    With ``narrowest`` (normals (K, 3) -> the narrowest width the robot reaches along each,
    e.g. :func:`~tensegrity_rs.openings.narrowest_along` over a pool) the widths lie
    instead a random ``fraction`` of the way from that narrowest width (0) to the nominal
    width (1), so the scene asks of every robot what it can do, however far it deforms.

    Example:
        >>> import tensegrity_rs as tr
        >>> len(random_course(tr.six_bar(), count=3).openings)
        3
        >>> c = random_course(tr.prism(4), 2, narrowest=lambda a: np.ones(len(a)),
        ...                   fraction=(0.0, 0.0))
        >>> [o.width for o in c.openings]
        [1.0, 1.0]
    """
    count, seed = integer(count, "count", 1), integer(seed, "seed", 0, SEED_MAX)
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0, np.pi, count)
    a = unit_directions(np.stack([np.zeros(count), np.cos(angle), np.sin(angle)], axis=1))
    u = rng.uniform(*fraction, count)
    if narrowest is not None:
        nominal = width(structure.nominal_positions, a)
        low = floats(narrowest(a), "narrowest")
        u = (low + u * (nominal - low)) / nominal
    return _scene(structure, a, u, f"random-{seed}")
