"""MuJoCo bridge: any structure (and a course's plates) as an MJCF model, equilibria settled
by simulation, and obstacle courses replayed at a finite actuation speed.

Our statics (:func:`~tensegrity_rs.solve_equilibrium`) are quasi-static: a robot that
changes its rest lengths at a finite speed may overshoot, snap to another equilibrium or
swing into a plate. The MJCF model has the same force law, so its static solutions are our
equilibria exactly; what it adds is inertia, damping and contact:

- every node is a body with a free joint, mass ``node_mass`` and a small sphere (radius
  ``node_radius``, a thousandth of the robot's diameter by default) that collides with
  plates only; gravity is off (our model is in the body frame, without gravity);
- every member is a spatial tendon between two node sites with ``stiffness`` = its
  stiffness and ``springlength`` = its rest length, so its force is ``k (l - rho)``, ours;
  ``cables="tension_only"`` gives cables the dead band ``springlength="0 rho"`` (no push);
  ``cables`` defaults to the structure's own ``cable_law`` for the model and its
  equilibria, and to ``"tension_only"`` for a course replay (the robot's cables cannot
  push; a replay with linear cables fails an opening where a cable pushed);
- the joints are damped, ``c = 2 zeta sqrt(lambda_min m)`` with ``lambda_min`` the
  smallest non-rigid eigenvalue of the nominal tangent stiffness: with equal node masses the
  damping is mass-proportional, every elastic mode decouples, the slowest one is damped
  with ratio ``zeta`` (``damping_ratio``, 1: critical) and every faster mode decays at the
  same rate ``omega_min = sqrt(lambda_min / m)``, so the model is at rest after a known
  number of time constants ``tau = 1 / omega_min`` (the deviation falls like
  ``(1 + t/tau) exp(-t/tau)``: below 1e-7 of the start after 19 tau);
- the time step is ``0.2 / omega_max`` (``omega_max`` from the largest eigenvalue);
  MuJoCo's semi-implicit ``Euler`` integrator takes the joint damping implicitly (so the
  spheres' spin, with its tiny inertia, is damped stably too).

MuJoCo is optional (``pip install tensegrity_rs[mujoco]``): :func:`to_mjcf` writes the
model without it; everything that simulates imports it on first use and says how to
install it when it is missing.

Example:
    >>> import tensegrity_rs as tr
    >>> xml = to_mjcf(tr.six_bar())
    >>> xml.count("<spatial"), xml.count("<body")
    (30, 12)
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import flag, floats, integer, real, structure_arg
from tensegrity_rs._summary import Summary, share, span
from tensegrity_rs.equilibrium import stiffness_matrix
from tensegrity_rs.structure import Structure

Cables = Literal["linear", "tension_only"]
Box = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]

NODE_MASS = 0.1
"""Default mass of a node (the six-bar then weighs 1.2 in the structure's units)."""
RADIUS_FRACTION = 1e-3
"""Default node sphere radius as a fraction of the robot's nominal diameter: small against
the certified clearances (about 0.0025 a side in the slots course), since our nodes are
points."""
STEP_FRACTION = 0.2
"""Time step times the fastest mode's angular frequency."""
INSTALL = "MuJoCo is not installed: pip install 'tensegrity_rs[mujoco]' (or 'mujoco>=3.2,<5')"


def _mujoco() -> ModuleType:
    """The ``mujoco`` package (imported on first use; absolute, so this module, which has the
    same last name, never shadows it). Headless machines render through EGL."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    try:
        import mujoco
    except ImportError as e:
        raise ImportError(INSTALL) from e
    if not hasattr(mujoco, "MjModel"):  # a script run from inside tensegrity_rs/ finds us
        raise ImportError(
            f"'import mujoco' found {mujoco.__file__}, not the MuJoCo package: run scripts "
            "from outside the tensegrity_rs folder (or as python -m)"
        )
    return mujoco


@dataclass(frozen=True)
class TimeScales:
    """The nominal configuration's modes: slowest and fastest angular frequencies (rad/s),
    the joint damping that gives the slowest mode ``damping_ratio``, the time step, and
    ``tau = 1 / omega_min``, the time constant every elastic mode decays with."""

    omega_min: float
    omega_max: float
    damping: float
    timestep: float

    @property
    def tau(self) -> float:
        return 1.0 / self.omega_min


def time_scales(
    structure: Structure, *, node_mass: float = NODE_MASS, damping_ratio: float = 1.0
) -> TimeScales:
    """Time scales of the MJCF model of ``structure`` (see the module notes).

    Example:
        >>> import tensegrity_rs as tr
        >>> t = time_scales(tr.six_bar())
        >>> round(t.omega_min, 2), round(t.tau * 1e3, 2), round(t.timestep * 1e3, 3)
        (22.35, 44.74, 1.314)
    """
    structure = structure_arg(structure)
    m = _positive(node_mass, "node_mass")
    zeta = _positive(damping_ratio, "damping_ratio")
    k = stiffness_matrix(structure, structure.nominal_positions, structure.rest_lengths)
    eig = np.linalg.eigvalsh(k)
    # Six rigid-body modes at zero; the nominal equilibrium is stable, so the next is > 0.
    lam_min, lam_max = float(eig[6]), float(eig[-1])
    w_min, w_max = np.sqrt(lam_min / m), np.sqrt(lam_max / m)
    return TimeScales(float(w_min), float(w_max), float(2 * zeta * m * w_min),
                      float(STEP_FRACTION / w_max))  # fmt: skip


def to_mjcf(
    structure: Structure,
    rest_lengths: ArrayLike | None = None,
    plates: Sequence[Box] | None = None,
    *,
    positions: ArrayLike | None = None,
    cables: Cables | None = None,
    node_mass: float = NODE_MASS,
    node_radius: float | None = None,
    damping_ratio: float = 1.0,
) -> str:
    """The MJCF model (an XML string) of ``structure`` at ``rest_lengths`` (m,) (default the
    nominal ones), nodes at ``positions`` (n, 3) (default nominal), with ``plates`` as boxes
    (centre (3,), axes (3, 3) rows, half extents (3,)), as :meth:`Course.plates
    <tensegrity_rs.course.Course.plates>` gives them. Needs no MuJoCo to write; where MuJoCo
    is installed the model is compiled once, and a model it rejects is an error naming
    ``structure``. Bodies are ``node_i``, tendons ``rod_i``/``cable_i`` (i the member
    index), plates ``plate_k`` in the given order.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> 'springlength="0 0.25"' in to_mjcf(s, cables="tension_only")
        True
    """
    structure = structure_arg(structure)
    rest = _rest_lengths(structure, rest_lengths)
    x = _positions(structure, positions)
    boxes = _plates(plates)
    tension_only = _tension_only(structure, cables)
    scales = time_scales(structure, node_mass=node_mass, damping_ratio=damping_ratio)
    diameter = _diameter(structure)
    radius = RADIUS_FRACTION * diameter if node_radius is None else node_radius
    radius = _positive(radius, "node_radius")
    f = lambda v: " ".join(f"{float(c):.17g}" for c in np.ravel(v))  # noqa: E731
    lines = [
        f'<mujoco model="tensegrity-{structure.num_nodes}-nodes">',
        '  <compiler angle="radian"/>',
        f'  <option timestep="{f(scales.timestep)}" gravity="0 0 0" integrator="Euler"/>',
        '  <visual><global offwidth="1280" offheight="960"/></visual>',
        '  <asset><texture type="skybox" builtin="gradient" rgb1="1 1 1" rgb2="0.75 0.8 0.88" '
        'width="64" height="64"/></asset>',
        "  <worldbody>",
        f'    <light pos="0 0 {f(10 * diameter)}" dir="0 0 -1" directional="true"/>',
    ]
    for k, (centre, axes, half) in enumerate(boxes):
        lines.append(
            f'    <geom name="plate_{k}" type="box" pos="{f(centre)}" xyaxes="{f(axes[:2])}" '
            f'size="{f(half)}" contype="0" conaffinity="1" rgba="0.55 0.55 0.55 0.3"/>'
        )
    for i, p in enumerate(x):
        # Spheres collide with plates only (contype 1 meets conaffinity 1 of the plates;
        # two spheres, 1 and 0, never meet): the robot's members do not collide, as in ours.
        lines += [
            f'    <body name="node_{i}" pos="{f(p)}">',
            f'      <joint name="node_{i}" type="free" damping="{f(scales.damping)}"/>',
            f'      <geom type="sphere" size="{f(radius)}" mass="{f(node_mass)}" '
            'contype="1" conaffinity="0" rgba="0.1 0.1 0.1 1"/>',
            f'      <site name="node_{i}" size="{f(0.02 * diameter)}" rgba="0.1 0.1 0.1 1"/>',
            "    </body>",
        ]
    lines += ["  </worldbody>", "  <tendon>"]
    for e, ((i, j), rod) in enumerate(zip(structure.members, structure.is_rod)):
        band = f"0 {f(rest[e])}" if tension_only[e] else f(rest[e])
        colour, width = ("0.55 0.18 0.02 1", 0.02) if rod else ("0.13 0.44 0.71 1", 0.006)
        lines += [
            f'    <spatial name="{"rod" if rod else "cable"}_{e}" '
            f'stiffness="{f(structure.stiffness[e])}" springlength="{band}" '
            f'width="{f(width * diameter)}" rgba="{colour}">',
            f'      <site site="node_{i}"/><site site="node_{j}"/>',
            "    </spatial>",
        ]
    lines += ["  </tendon>", "</mujoco>", ""]
    xml = "\n".join(lines)
    try:
        mujoco = _mujoco()
    except ImportError:
        return xml
    _compile(mujoco, xml)
    return xml


def load_model(structure: Structure, rest_lengths: ArrayLike | None = None, plates=None, **kw):
    """The compiled ``mujoco.MjModel`` of :func:`to_mjcf` (same arguments).

    Example:
        >>> import tensegrity_rs as tr
        >>> load_model(tr.six_bar()).ntendon
        30
    """
    return _compile(_mujoco(), to_mjcf(structure, rest_lengths, plates, **kw))


def _compile(mujoco: ModuleType, xml: str):
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as e:
        raise _core.TensegrityInputError(f"structure: MuJoCo rejects its model: {e}") from None


def node_positions(model: Any, data: Any) -> NDArray[np.float64]:
    """The (n, 3) node positions of a model of :func:`to_mjcf` (its free joints' positions)."""
    return data.qpos.reshape(-1, 7)[:, :3].copy()


def set_rest_lengths(model: Any, rest_lengths: NDArray[np.float64], cables: NDArray) -> None:
    """Sets the tendons' spring lengths: ``[rho, rho]``, or ``[0, rho]`` where ``cables``
    (a (m,) mask) marks the tension-only ones."""
    model.tendon_lengthspring[:, 1] = rest_lengths
    model.tendon_lengthspring[:, 0] = np.where(cables, 0.0, rest_lengths)


def settle(
    structure: Structure,
    rest_lengths: ArrayLike,
    initial: ArrayLike | None = None,
    *,
    time_constants: float = 60.0,
    cables: Cables | None = None,
    node_mass: float = NODE_MASS,
    damping_ratio: float = 1.0,
    progress: bool = False,
) -> NDArray[np.float64]:
    """Node positions MuJoCo comes to rest at, for rest lengths (m,) or (B, m), starting at
    rest from ``initial`` (n, 3) (default the nominal shape) and simulating
    ``time_constants`` time constants ``tau`` of the nominal slowest mode (the default 60
    leaves room for rest lengths whose slowest mode is softer than the nominal one). One
    compiled model serves the batch: only its spring lengths change. Positions are in
    MuJoCo's world frame, which differs from our body frame by a rigid motion: compare
    pairwise distances (:func:`pairwise_distances`).

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> x = settle(s, s.rest_lengths)
        >>> bool(abs(x - s.nominal_positions).max() < 1e-9)
        True
    """
    from tqdm.auto import tqdm

    mujoco = _mujoco()
    structure = structure_arg(structure)
    cables = _cable_law(structure, cables)
    rest = floats(rest_lengths, "rest_lengths")
    batched = rest.ndim == 2
    rest = np.atleast_2d(rest)
    if len(rest) == 0:
        raise _core.TensegrityInputError("rest_lengths: needs at least one rest-length vector")
    for r in rest:
        _rest_lengths(structure, r)
    spans = _positive(time_constants, "time_constants")
    model = load_model(structure, rest[0], positions=initial, cables=cables,
                       node_mass=node_mass, damping_ratio=damping_ratio)  # fmt: skip
    scales = time_scales(structure, node_mass=node_mass, damping_ratio=damping_ratio)
    steps = int(np.ceil(spans * scales.tau / model.opt.timestep))
    data = mujoco.MjData(model)
    mask = _tension_only(structure, cables)
    out = np.empty((len(rest), structure.num_nodes, 3))
    for b in tqdm(range(len(rest)), desc="mujoco settle", disable=not progress, leave=False):
        mujoco.mj_resetData(model, data)  # back to the initial positions, at rest
        set_rest_lengths(model, rest[b], mask)
        mujoco.mj_step(model, data, nstep=steps)
        out[b] = node_positions(model, data)
    return out if batched else out[0]


def pairwise_distances(positions: ArrayLike) -> NDArray[np.float64]:
    """Distances between every two nodes of (..., n, 3) positions, (..., n (n - 1) / 2)."""
    x = np.asarray(positions, dtype=float)
    i, j = np.triu_indices(x.shape[-2], 1)
    return np.linalg.norm(x[..., i, :] - x[..., j, :], axis=-1)


# Course replay ------------------------------------------------------------------------------


@dataclass(frozen=True, repr=False)
class OpeningReplay(Summary):
    """One opening of a MuJoCo replay.

    ``deviation``: the largest pairwise-distance error against the planned shape (the
    quasi-static equilibrium at the same rest lengths, compared at every planned step of the
    transition and every 5th simulation step of holding a shape), from the previous gap centre
    to this one (for the last opening, on to the end). ``end_error``: the largest node
    distance from the certified configuration (placed in the gap) when the robot's
    placement is at the gap centre; ``certified`` when at most the tolerance. ``contacts``:
    MuJoCo's contacts of node spheres with this opening's plates, as distinct (node, plate)
    pairs; ``penetration`` the deepest (0 without contact). ``planned``: the plan fitted
    the opening on a continuous, collision-free transition. ``slack``: some cable was
    shorter than its rest length at a compared step (a transient; the plan's own steps keep
    every cable taut). ``pushed``: slack while the replay's cables follow the linear law,
    which then pushes through the cable, as no real cable can: such an opening does not
    pass (the default tension-only replay lets the cable go slack instead).
    """

    index: int
    planned: bool
    deviation: float
    end_error: float
    certified: bool
    contacts: int
    penetration: float
    morph_time: float
    slack: bool
    pushed: bool

    @property
    def passed(self) -> bool:
        return self.planned and self.certified and self.contacts == 0 and not self.pushed

    def _summary(self) -> dict[str, object]:
        return {
            "index": self.index,
            "passed": self.passed,
            "deviation": f"{self.deviation:.3g}",
            "end_error": f"{self.end_error:.3g}",
            "certified": self.certified,
            "contacts": self.contacts,
            "penetration": f"{self.penetration:.3g}",
            "morph_time": f"{self.morph_time:.3g}",
            "slack": self.slack,
            "pushed": self.pushed,
        }


@dataclass(frozen=True, repr=False)
class Replay(Summary):
    """A course replayed in MuJoCo at an actuation ``speed`` (rest length per second).

    ``frames`` (F, n, 3) are world node positions sampled along the run at ``times`` (F,),
    for figures, ``at_openings`` the indices of the frames at the gap centres; ``tolerance``
    is the absolute ``end_error`` bound of ``certified``; ``result`` the replayed
    :class:`~tensegrity_rs.course.CourseResult`.
    """

    speed: float
    travel_speed: float
    tolerance: float
    cables: str
    damping_ratio: float
    openings: list[OpeningReplay]
    duration: float
    frames: NDArray[np.float64] = field(repr=False)
    times: NDArray[np.float64] = field(repr=False)
    at_openings: NDArray[np.int64] = field(repr=False)
    result: Any = field(repr=False)

    @property
    def passed(self) -> bool:
        return all(o.passed for o in self.openings)

    def _summary(self) -> dict[str, object]:
        runs = self.openings
        return {
            "speed": f"{self.speed:.4g}",
            "passed": self.passed,
            "openings": len(runs),
            "certified": share([o.certified for o in runs]),
            "contacts": sum(o.contacts for o in runs),
            "deviation": span([o.deviation for o in runs], ".3g"),
            "end_error": span([o.end_error for o in runs], ".3g"),
            "duration": f"{self.duration:.3g}",
        }

    def _details(self) -> list[dict[str, object]]:
        return [o._summary() for o in self.openings]

    def table(self) -> str:
        """A markdown table, one row per opening."""
        rows = [
            "| opening | passed | deviation | end error | certified | contacts | penetration "
            "| morph time (s) | slack |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for o in self.openings:
            rows.append(
                f"| {o.index} | {o.passed} | {o.deviation:.2e} | {o.end_error:.2e} "
                f"| {o.certified} | {o.contacts} | {o.penetration:.2e} | {o.morph_time:.3g} "
                f"| {o.slack}{' (pushed)' if o.pushed else ''} |"
            )
        return "\n".join(rows)


def replay_course(
    result: Any,
    speed: float,
    *,
    travel_speed: float | None = None,
    tolerance: float | None = None,
    cables: Cables | None = None,
    node_mass: float = NODE_MASS,
    damping_ratio: float = 1.0,
    hold_orientation: bool = True,
    frames_per_segment: int = 8,
) -> Replay:
    """Replays a :class:`~tensegrity_rs.course.CourseResult` in MuJoCo at an actuation
    ``speed`` (rest length per second).

    The robot follows the planned run (the legs of ``run_course``'s frames): per opening it
    leaves the previous plates holding its shape at ``travel_speed`` (default one nominal
    diameter per second), then morphs along the planned transition (its rest-length path,
    each step timed so that no rest length changes faster than ``speed``) while it travels
    to the front of the next plates, arriving as the morph ends, as the plan draws it; then
    it enters the plates holding the new shape at ``travel_speed`` and passes the gap
    centre. The travel is kinematic: every step all node positions are translated by the
    plan's displacement, a rigid motion, which changes no member length and so no internal
    force, and leaves the velocities (the robot's own motion) as they are; with
    ``hold_orientation`` (default) the robot is also turned back onto our body frame (as the
    plan assumes; free, a robot with no angular momentum still turns a little as its shape
    changes, about 1e-3 over the slots course). The morph, the damping and the contacts with
    the plates are MuJoCo's. ``tolerance`` (default a thousandth of the nominal diameter)
    bounds ``end_error`` for ``certified``. ``cables`` (default ``"tension_only"``: the
    robot's cables cannot push, whatever the structure's law; ``"linear"`` replays the
    spring model), ``node_mass`` and ``damping_ratio`` are :func:`to_mjcf`'s;
    ``frames_per_segment`` frames a leg are kept for figures. An opening passes when the
    plan fitted it, the robot ends certified, touches no plate and no cable pushed.

    Example:
        >>> import tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = run_course(s, preset_course(s), steps=5, frames_per_segment=2)
        >>> replay_course(r, 0.05).passed
        True
    """
    mujoco = _mujoco()
    from tensegrity_rs.course import CourseResult, _waypoints

    if not isinstance(result, CourseResult):
        raise _core.TensegrityInputError(
            f"result: must be a tensegrity_rs.course.CourseResult, got {type(result).__name__}"
        )
    speed = _positive(speed, "speed")
    hold_orientation = flag(hold_orientation, "hold_orientation")
    structure, course = result.structure, result.course
    # The replay is the robot, whose cables cannot push, whatever law the plan was solved
    # with: at the plan's equilibria every cable is taut, where the two laws agree.
    cables = "tension_only" if cables is None else cables
    diameter = _diameter(structure)
    v = diameter if travel_speed is None else _positive(travel_speed, "travel_speed")
    tol = 1e-3 * diameter if tolerance is None else _positive(tolerance, "tolerance")
    per_segment = integer(frames_per_segment, "frames_per_segment", 1)
    boxes = [box for k in range(len(course.openings)) for box in course.plates(k)]
    x0 = structure.nominal_positions
    start = course.start - x0.mean(axis=0)
    model = load_model(structure, None, boxes, positions=x0 + start, cables=cables,
                       node_mass=node_mass, damping_ratio=damping_ratio)  # fmt: skip
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    owners = [k for k in range(len(course.openings)) for _ in course.plates(k)]
    plate_of = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"plate_{b}"): owner
                for b, owner in enumerate(owners)}  # fmt: skip
    sim = _Simulation(mujoco, model, data, _tension_only(structure, cables), ~structure.is_rod,
                      x0, plate_of, hold_orientation, per_segment)  # fmt: skip
    deviations, ends, morph_times, at_openings, slacks = [], [], [], [], []
    place, shape = start, x0
    for k, run in enumerate(result.openings):
        t = run.transition
        points = _waypoints(course, place, run.placement, t.positions, k - 1 if k else None, k)
        sim.deviation, sim.slack = 0.0, False
        sim.hold(shape, points[0], points[1], v)
        morph_times.append(sim.morph(t.rest_lengths, t.positions, points[1:-1], speed))
        target = run.morph.positions[0]
        sim.hold(target, points[-2], points[-1], v)
        ends.append(float(np.abs(sim.positions() - (target + run.placement)).max()))
        at_openings.append(len(sim.frames))
        sim.frames.append(sim.positions())
        sim.times.append(float(data.time))
        deviations.append(sim.deviation)
        slacks.append(sim.slack)
        place, shape = run.placement, target
    end = course.end - shape.mean(axis=0)
    points = _waypoints(course, place, end, shape[None], len(result.openings) - 1)
    sim.deviation, sim.slack = 0.0, False
    for p, q in zip(points[:-1], points[1:], strict=True):
        sim.hold(shape, p, q, v)
    deviations[-1] = max(deviations[-1], sim.deviation)
    slacks[-1] = slacks[-1] or sim.slack
    openings = [
        OpeningReplay(
            k,
            run.fitted and run.transition.continuous and run.collisions == 0,
            deviations[k],
            ends[k],
            ends[k] <= tol,
            len(sim.contacts.get(k, ())),
            sim.penetration.get(k, 0.0),
            morph_times[k],
            slacks[k],
            slacks[k] and cables == "linear",
        )  # fmt: skip
        for k, run in enumerate(result.openings)
    ]
    return Replay(speed, v, tol, cables, float(damping_ratio), openings, float(data.time),
                  np.array(sim.frames), np.array(sim.times), np.array(at_openings),
                  result)  # fmt: skip


class _Simulation:
    """The replay's stepping: kinematic carrying, spring lengths, contacts, deviations."""

    # Shape deviations while a shape is held are sampled every this many steps (a few ms,
    # far below the slowest period); at every planned step of a morph they are exact.
    EVERY = 5

    def __init__(self, mujoco, model, data, mask, cables, nominal, plate_of, hold_orientation,
                 per_segment):  # fmt: skip
        self.mj, self.model, self.data, self.mask = mujoco, model, data, mask
        self.dt = model.opt.timestep
        self.nominal = nominal - nominal.mean(axis=0)
        self.plate_of, self.per_segment = plate_of, per_segment
        self.hold_orientation = hold_orientation
        nodes = len(nominal)
        # Views into MuJoCo's state: writing them moves the nodes.
        self.xyz = data.qpos.reshape(nodes, 7)[:, :3]
        self.vel = data.qvel.reshape(nodes, 6)[:, :3]
        self.deviation, self.count, self.slack = 0.0, 0, False
        self.cables = cables
        self.contacts: dict[int, set] = {}
        self.penetration: dict[int, float] = {}
        self.frames: list = []
        self.times: list = []

    def positions(self) -> NDArray[np.float64]:
        return self.xyz.copy()

    def _compare(self, planned: NDArray[np.float64]) -> None:
        error = np.abs(pairwise_distances(self.xyz) - pairwise_distances(planned)).max()
        self.deviation = max(self.deviation, float(error))
        short = self.data.ten_length[self.cables] < self.model.tendon_lengthspring[self.cables, 1]
        self.slack = self.slack or bool(short.any())

    def _step(self, shift: NDArray[np.float64]) -> None:
        """One step carried by ``shift``, a rigid translation; every ``EVERY`` steps, holding
        the orientation, also the rigid rotation about the centroid back onto our body frame
        (Kabsch onto the nominal shape, velocities turned with it; between two the robot
        turns by far less than a microradian). Rigid motions change no member length."""
        self.xyz += shift
        self.count += 1
        if self.hold_orientation and self.count % self.EVERY == 0:
            centre = self.xyz.mean(axis=0)
            p = self.xyz - centre
            u, _, vt = np.linalg.svd(p.T @ self.nominal)
            if np.linalg.det(u @ vt) < 0:
                u[:, -1] *= -1
            rotation = u @ vt  # row vectors: p @ rotation is p aligned onto the nominal shape
            self.xyz[:] = centre + p @ rotation
            self.vel[:] = self.vel @ rotation
        self.mj.mj_step(self.model, self.data)
        d = self.data
        if d.ncon:
            for c in d.contact[: d.ncon]:
                plate, node = (c.geom1, c.geom2) if c.geom1 in self.plate_of else (c.geom2, c.geom1)
                k = self.plate_of[plate]
                self.contacts.setdefault(k, set()).add((node, plate))
                self.penetration[k] = max(self.penetration.get(k, 0.0), float(-c.dist))

    def _frame(self, steps: int, j: int) -> None:
        if j % max(steps // self.per_segment, 1) == 0:
            self.frames.append(self.positions())
            self.times.append(float(self.data.time))

    def _leg_steps(self, p0, p1, v) -> int:
        steps = float(np.linalg.norm(p1 - p0) / v / self.dt)
        _check_steps(steps, self.dt, "travel_speed")
        return max(int(np.ceil(steps)), 1)

    def hold(self, shape, p0, p1, v) -> None:
        """Travel from p0 to p1 at speed v with the spring lengths as they are."""
        steps = self._leg_steps(p0, p1, v)
        shift = (p1 - p0) / steps
        for j in range(steps):
            self._step(shift)
            if j % self.EVERY == 0 or j == steps - 1:
                self._compare(shape)
            self._frame(steps, j)

    def morph(self, rests, shapes, route, speed) -> float:
        """Travel along the polyline ``route`` (P, 3) while the spring lengths follow
        ``rests``, no actuated one faster than ``speed``; travel and morph start and end
        together, as the plan draws them, so the robot reaches the next plates as the morph
        ends. Each planned shape is compared when its step is reached. Returns the morph's
        time."""
        changes = np.abs(np.diff(rests, axis=0)).max(axis=1)
        _check_steps(float(np.sum(changes / speed / self.dt)), self.dt, "speed")
        counts = np.maximum(np.ceil(changes / speed / self.dt).astype(int), 1)
        steps = int(counts.sum())
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
        along = [np.interp(np.linspace(0, arc[-1], steps + 1), arc, route[:, c]) for c in range(3)]
        shifts = np.diff(np.column_stack(along), axis=0)
        j = 0
        for q, count in enumerate(counts):
            for s in range(1, count + 1):
                rest = rests[q] + s / count * (rests[q + 1] - rests[q])
                set_rest_lengths(self.model, rest, self.mask)
                self._step(shifts[j])
                self._frame(steps, j)
                j += 1
            self._compare(shapes[q + 1])
        return steps * self.dt


@dataclass(frozen=True, repr=False)
class SpeedSearch(Summary):
    """Result of :func:`fastest_speed`: the fastest passing speed found (None when even the
    slowest fails), the first failing one above it (None when every speed tried passes),
    the replays at ``passing`` (``replay``) and at ``failing`` (``failure``), and every
    ``(speed, passed)`` tried, in order."""

    passing: float | None
    failing: float | None
    replay: Replay | None = field(repr=False)
    failure: Replay | None = field(repr=False)
    tried: list[tuple[float, bool]] = field(repr=False)

    def _summary(self) -> dict[str, object]:
        fmt = lambda v: "none" if v is None else f"{v:.3g}"  # noqa: E731
        return {"passing": fmt(self.passing), "failing": fmt(self.failing),
                "replays": len(self.tried)}  # fmt: skip


def fastest_speed(
    result: Any,
    *,
    slowest: float = 0.01,
    factor: float = 2.0,
    fastest: float = 100.0,
    refine: int = 3,
    **replay: Any,
) -> SpeedSearch:
    """The fastest actuation speed at which :func:`replay_course` passes every opening.

    A ladder from ``slowest`` up by ``factor`` (at most ``fastest``) finds the first
    failing speed, then ``refine`` geometric bisections narrow the step between it and the
    last passing one. ``replay`` goes to :func:`replay_course`. Passing need not be
    monotone in speed; the ladder reports the first failure from below.

    Example:
        >>> import tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = run_course(s, preset_course(s), steps=5, frames_per_segment=2)
        >>> fastest_speed(r, slowest=1.0, fastest=1.0)
        SpeedSearch(passing=1, failing=none, replays=1)
    """
    low, high, f = (_positive(slowest, "slowest"), _positive(fastest, "fastest"),
                    _positive(factor, "factor"))  # fmt: skip
    if f <= 1:
        raise _core.TensegrityInputError(f"factor: must be > 1, got {factor}")
    if high < low:
        raise _core.TensegrityInputError(
            f"fastest: must be at least slowest ({slowest}), got {fastest}"
        )
    refine = integer(refine, "refine")
    tried: list[tuple[float, bool]] = []
    best: Replay | None = None
    worst: Replay | None = None

    def attempt(speed: float) -> bool:
        nonlocal best, worst
        run = replay_course(result, speed, **replay)
        tried.append((speed, run.passed))
        if run.passed:
            best = run
        else:
            worst = run
        return run.passed

    speed = low
    while speed <= high * (1 + 1e-12) and attempt(speed):
        speed *= f
    if best is not None and worst is not None:
        for _ in range(refine):
            attempt(float(np.sqrt(best.speed * worst.speed)))
    speeds = [None if r is None else r.speed for r in (best, worst)]
    return SpeedSearch(*speeds, best, worst, tried)


def render_frames(
    replay: Replay,
    folder: str | os.PathLike[str],
    frames: Sequence[int] | None = None,
    *,
    width: int = 640,
    height: int = 480,
    name: str = "mujoco",
) -> list[Path]:
    """PNGs of replay frames, written to ``folder`` as ``{name}-{frame}.png`` (default: the
    robot at every gap centre, ``{name}-opening-{k}.png``): MuJoCo's own renderer where an
    OpenGL context opens (headless through EGL), otherwise our matplotlib view of the same
    MuJoCo states
    (:func:`~tensegrity_rs.plotting.draw_configuration` between the plates). Returns the
    paths; the renderer used is in :data:`LAST_RENDERER`.

    Example:
        >>> import tempfile, tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = replay_course(run_course(s, preset_course(s), steps=4, frames_per_segment=2), 1)
        >>> [p.name for p in render_frames(r, tempfile.mkdtemp(), [0])]
        ['mujoco-0.png']
    """
    global LAST_RENDERER
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    picks = list(replay.at_openings if frames is None else frames)
    for f in picks:
        integer(f, "frames", 0, len(replay.frames) - 1)
    width, height = integer(width, "width", 16, 4096), integer(height, "height", 16, 4096)
    paths = [folder / f"{name}-{int(f)}.png" for f in picks]
    if frames is None:
        paths = [folder / f"{name}-opening-{k}.png" for k in range(len(picks))]
    try:
        _render_mujoco(replay, picks, paths, width, height)
        LAST_RENDERER = "mujoco"
    except NoGLContext:  # no EGL/OSMesa, no display: draw the same states ourselves
        _render_matplotlib(replay, picks, paths)
        LAST_RENDERER = "matplotlib"
    return paths


class NoGLContext(RuntimeError):
    """MuJoCo's renderer could not open an OpenGL context here (any other failure of the
    renderer is an error, not a reason to fall back)."""


# Exit status of the renderer's child process when no OpenGL context opens.
_NO_CONTEXT_STATUS = 3


LAST_RENDERER = ""
"""``"mujoco"`` or ``"matplotlib"``: which renderer :func:`render_frames` used last."""


def _render_mujoco(replay: Replay, picks, paths, width, height) -> None:
    """MuJoCo's renderer, in a child process: its OpenGL (Mesa's EGL) loads the system's
    LLVM, and a later ``import triton`` (which torch does when it trains) in the same
    process crashes on the clash of the two LLVMs (seen with Mesa's libLLVM-15), so the
    renderer never runs in the caller's process."""
    import json
    import subprocess
    import sys
    import tempfile

    result = replay.result
    course, structure = result.course, result.structure
    boxes = [box for k in range(len(course.openings)) for box in course.plates(k)]
    xml = to_mjcf(structure, None, boxes, cables=replay.cables,
                  damping_ratio=replay.damping_ratio)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        job = Path(tmp)
        np.save(job / "frames.npy", np.array([replay.frames[f] for f in picks]))
        spec = {"xml": xml, "width": width, "height": height, "paths": [str(p) for p in paths],
                "distance": 2.2 * course.plate_size}  # fmt: skip
        (job / "job.json").write_text(json.dumps(spec))
        code = "import sys; from tensegrity_rs.mujoco import _render_job; _render_job(sys.argv[1])"
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        done = subprocess.run([sys.executable, "-c", code, str(job)], env=env,
                              capture_output=True, text=True)  # fmt: skip
        why = done.stderr.strip()[-500:]
        # A signal (a GL driver crashing on start-up, typically) counts as no context too.
        if done.returncode == _NO_CONTEXT_STATUS or done.returncode < 0:
            raise NoGLContext(f"no OpenGL context for MuJoCo's renderer: {why}")
        if done.returncode != 0:
            raise RuntimeError(f"MuJoCo's renderer failed: {why}")


def _render_job(folder: str) -> None:
    """The child process of :func:`_render_mujoco`: renders ``folder``'s job."""
    import json
    import sys

    from PIL import Image

    mujoco = _mujoco()
    job = Path(folder)
    spec = json.loads((job / "job.json").read_text())
    frames = np.load(job / "frames.npy")
    model = mujoco.MjModel.from_xml_string(spec["xml"])
    width, height = spec["width"], spec["height"]
    model.vis.global_.offwidth, model.vis.global_.offheight = width, height
    data = mujoco.MjData(model)
    camera = mujoco.MjvCamera()
    camera.distance = spec["distance"]
    camera.azimuth, camera.elevation = 150.0, -20.0
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as e:  # the context: EGL/OSMesa/GLFW missing or refusing
        print(f"{type(e).__name__}: {e}", file=sys.stderr)
        sys.exit(_NO_CONTEXT_STATUS)
    with renderer:
        for x, path in zip(frames, spec["paths"], strict=True):
            data.qpos.reshape(-1, 7)[:, :3] = x
            mujoco.mj_forward(model, data)
            camera.lookat[:] = x.mean(axis=0)
            renderer.update_scene(data, camera)
            Image.fromarray(renderer.render()).save(path)


def _render_matplotlib(replay: Replay, picks, paths) -> None:
    from tensegrity_rs.plotting import draw_configuration, draw_plates, plt, set_equal_3d

    result = replay.result
    for f, path in zip(picks, paths):
        x = replay.frames[f]
        fig = plt.figure(figsize=(5, 5))
        ax = fig.add_subplot(projection="3d")
        draw_plates(ax, result.course)
        draw_configuration(ax, result.structure, x)
        set_equal_3d(ax, np.vstack([x - result.course.plate_size / 2,
                                    x + result.course.plate_size / 2]))  # fmt: skip
        ax.set_title(f"MuJoCo, t = {replay.times[f]:.2f} s, speed {replay.speed:.3g}/s")
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)


def course_report(
    result: Any,
    speed: float | None,
    folder: str | os.PathLike[str] | None = None,
    *,
    damping_ratio: float = 1.0,
    **search: Any,
) -> tuple[list[str], Replay | None]:
    """Markdown lines on a course in MuJoCo, and the replay they describe: at ``speed``, or,
    with None, :func:`fastest_speed` first (``search`` goes to it, e.g. ``slowest``) and
    the replay at the fastest passing speed. With ``folder``, frames at the gap centres are
    rendered there (:func:`render_frames`) and linked. The ``tensegrity course --mujoco``
    option and the demo's report print these lines; the replay is None when no speed of
    the ladder passes.

    Example:
        >>> import tensegrity_rs as tr
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = run_course(s, preset_course(s), steps=4, frames_per_segment=2)
        >>> lines, replay = course_report(r, 0.5)
        >>> replay.passed, replay.cables
        (True, 'tension_only')
        >>> lines[0].endswith("(damping ratio 1, tension_only cables): passed=True")
        True
    """
    name = result.course.name
    lines = []
    if speed is None:
        found = fastest_speed(result, damping_ratio=damping_ratio, **search)
        passing, failing = found.passing, found.failing
        lines.append(
            f"Fastest actuation speed that passes every opening of {name} (damping ratio "
            f"{damping_ratio:g}): "
            + ("none of the ladder" if passing is None else f"{passing:.3g} rest length/s")
            + ("" if failing is None else f"; {failing:.3g} fails")
            + ("" if failing is not None or passing is None else " (every speed tried passes)")
            + f"; {len(found.tried)} replays"
        )
        if found.failure is not None:
            lines[-1] += f". At {found.failing:.3g}: " + "; ".join(
                f"opening {o.index} end error {o.end_error:.2g}, {o.contacts} contacts "
                f"(deepest {o.penetration:.2g})" + (", a cable pushed" if o.pushed else "")
                for o in found.failure.openings
                if not o.passed
            )
        lines.append("")
        if found.replay is None:
            return lines, None
        replay = found.replay
    else:
        replay = replay_course(result, speed, damping_ratio=damping_ratio)
    lines += [
        f"MuJoCo replay of {name} at {replay.speed:.3g} rest length/s (damping ratio "
        f"{damping_ratio:g}, {replay.cables} cables): passed={replay.passed}",
        "",
        replay.table(),
        "",
    ]
    if folder is not None:
        lines += frame_lines(replay, folder)
    return lines, replay


def frame_lines(replay: Replay, folder: str | os.PathLike[str]) -> list[str]:
    """Renders ``replay``'s frames at the gap centres into ``folder`` (:func:`render_frames`,
    named after the course) and returns the markdown lines that link them.

    Example:
        >>> import tensegrity_rs as tr, tempfile
        >>> from tensegrity_rs.course import preset_course, run_course
        >>> s = tr.six_bar()
        >>> r = run_course(s, preset_course(s), steps=4, frames_per_segment=2)
        >>> frame_lines(replay_course(r, 0.5), tempfile.mkdtemp())[0].startswith("![slots")
        True
    """
    paths = render_frames(replay, folder, name=f"{replay.result.course.name}-mujoco")
    return [" ".join(f"![{p.stem}]({p.name})" for p in paths) + f" ({LAST_RENDERER})", ""]


def parse_speed(text: str) -> float | None:
    """A ``--mujoco`` value: a speed > 0 (rest length per second), or ``fastest`` (None).

    Example:
        >>> parse_speed("0.5"), parse_speed("fastest")
        (0.5, None)
    """
    if text == "fastest":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise _core.TensegrityInputError(
            f"--mujoco: must be a speed > 0 (rest length per second) or 'fastest', got {text!r}"
        )
    return value


# Argument checks ----------------------------------------------------------------------------


def _positive(value: Any, name: str) -> float:
    number = real(value, name)
    if not (np.isfinite(number) and number > 0):
        raise _core.TensegrityInputError(f"{name}: must be finite and > 0, got {value!r}")
    return number


def _diameter(structure: Structure) -> float:
    from tensegrity_rs.course import nominal_diameter

    return nominal_diameter(structure)


MAX_STEPS = 2_000_000
"""Most MuJoCo time steps one morph or one leg of travel may take (about 45 min simulated
for the six-bar, minutes of computing): a slower speed is refused rather than run."""


def _check_steps(steps: float, dt: float, name: str) -> None:
    if not steps <= MAX_STEPS:
        raise _core.TensegrityInputError(
            f"{name}: too slow: one leg would take {steps:.3g} time steps of {dt:.3g} s "
            f"(over {MAX_STEPS:,}, {MAX_STEPS * dt:.0f} s simulated); choose a faster speed"
        )


def _cable_law(structure: Structure, cables: str | None) -> str:
    """The cables' law of the model: ``cables``, or the structure's own when None."""
    return structure.cable_law if cables is None else cables


def _tension_only(structure: Structure, cables: str | None) -> NDArray[np.bool_]:
    cables = _cable_law(structure, cables)
    if cables not in ("linear", "tension_only"):
        raise _core.TensegrityInputError(
            f"cables: must be 'linear' or 'tension_only', got {cables!r}"
        )
    return ~structure.is_rod if cables == "tension_only" else np.zeros_like(structure.is_rod)


def _rest_lengths(structure: Structure, rest_lengths: ArrayLike | None) -> NDArray[np.float64]:
    if rest_lengths is None:
        return structure.rest_lengths
    rest = floats(rest_lengths, "rest_lengths")
    if rest.shape != (structure.num_members,):
        raise _core.TensegrityInputError(
            f"rest_lengths: must have shape ({structure.num_members},), got {rest.shape}"
        )
    # MuJoCo reads a negative spring length as "take it from the initial pose": refuse it.
    if not (np.isfinite(rest).all() and (rest >= 0).all()):
        raise _core.TensegrityInputError("rest_lengths: must be finite and >= 0")
    return rest


def _positions(structure: Structure, positions: ArrayLike | None) -> NDArray[np.float64]:
    if positions is None:
        return structure.nominal_positions
    x = floats(positions, "positions")
    if x.shape != (structure.num_nodes, 3) or not np.isfinite(x).all():
        raise _core.TensegrityInputError(
            f"positions: must be finite with shape ({structure.num_nodes}, 3), got {x.shape}"
        )
    return x


def _plates(plates: Sequence[Box] | None) -> list[Box]:
    boxes = []
    for k, box in enumerate(plates or ()):
        try:
            centre, axes, half = (floats(v, "plates") for v in box)
        except (TypeError, ValueError):
            raise _core.TensegrityInputError(
                f"plates: item {k} must be (centre (3,), axes (3, 3), half extents (3,))"
            ) from None
        ok = centre.shape == (3,) and axes.shape == (3, 3) and half.shape == (3,)
        if not (ok and np.isfinite(centre).all() and np.isfinite(axes).all()
                and np.isfinite(half).all() and (half > 0).all()):  # fmt: skip
            raise _core.TensegrityInputError(
                f"plates: item {k} must be (centre (3,), axes (3, 3), half extents (3,) > 0), "
                "finite"
            )
        if np.abs(axes @ axes.T - np.eye(3)).max() > 1e-9:
            raise _core.TensegrityInputError(f"plates: item {k} axes must be orthonormal rows")
        boxes.append((centre, axes, half))
    return boxes
