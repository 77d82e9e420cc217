"""Obstacle course: certified openings, continuous transitions, collision-free frames."""

from __future__ import annotations

import numpy as np
import pytest

import tensegrity_rs as tr
from tensegrity_rs.course import (
    Course,
    boxes_intersect,
    morph_path,
    points_in_box,
    preset_course,
    random_course,
    run_course,
)
from tensegrity_rs.passability import min_rod_distance


def numpy_width(x: np.ndarray, a: np.ndarray) -> float:
    s = x @ a
    return float(s.max() - s.min())


@pytest.fixture(scope="module")
def slots(robot):
    return run_course(robot, preset_course(robot, "slots"), steps=10, frames_per_segment=8)


def test_preset_course_is_passed_with_verified_configurations(robot, slots) -> None:
    assert slots.passed
    for r in slots.openings:
        o = slots.course.openings[r.index]
        again = tr.solve_equilibrium(robot, r.morph.rest_lengths[0])
        assert again.converged and again.stable
        assert numpy_width(again.positions, o.normal) <= o.width * (1 + 1e-9)
        assert r.clearance == pytest.approx(o.width - numpy_width(r.morph.positions[0], o.normal))
        # Placed in the gap: every node between the two plate planes.
        s = (r.morph.positions[0] + r.placement - o.position) @ o.normal
        assert s.min() >= -o.width / 2 - 1e-12 and s.max() <= o.width / 2 + 1e-12


def test_transitions_are_stable_small_steps_ending_on_the_certificate(robot, slots) -> None:
    for r in slots.openings:
        t = r.transition
        assert t.continuous and t.stable.all() and t.steps >= 10
        np.testing.assert_allclose(t.positions[-1], r.morph.positions[0], atol=1e-6)
        np.testing.assert_allclose(t.rest_lengths[-1], r.morph.rest_lengths[0])


def test_every_frame_is_clear_of_every_plate(robot, slots) -> None:
    boxes = [b for k in range(len(slots.course.openings)) for b in slots.course.plates(k)]
    for frame in slots.frames:
        for box in boxes:
            assert not points_in_box(frame, box).any()


def test_random_course_and_an_impossible_opening(robot) -> None:
    course = random_course(robot, count=3, seed=1)
    o = course.openings
    hard = Course.from_arrays([p.position for p in o], [p.normal for p in o],
                              [o[0].width, 0.05, o[2].width])  # fmt: skip
    result = run_course(robot, hard, steps=5, frames_per_segment=4, bounds=(0.2, 0.3))
    fitted = [r.fitted for r in result.openings]
    assert fitted == [True, False, True]  # the rest of the course is still computed
    assert result.openings[1].morph.source[0] == "cannot_fit"
    assert result.openings[1].clearance < 0 and not result.passed


def test_a_jump_to_another_shape_is_not_continuous(robot) -> None:
    to = robot.full_rest_lengths(np.full(24, 0.27))
    x_to = tr.solve_equilibrium(robot, to).positions
    ok = morph_path(robot, robot.rest_lengths, robot.nominal_positions, to, x_to, steps=8)
    assert ok.continuous and ok.route == "direct"
    wrong = morph_path(robot, robot.rest_lengths, robot.nominal_positions, to, -x_to, steps=8)
    assert not wrong.continuous


def test_a_transition_through_a_slack_cable_or_touching_rods_is_not_continuous(robot) -> None:
    # Cable 3 at a rest length of 0.6 is slack at the end: a real cable would not push.
    to = robot.full_rest_lengths(np.full(24, 0.25))
    to[3] = 0.6
    eq = tr.solve_equilibrium(robot, to)
    assert eq.converged and eq.stable and eq.slack[3]
    t = morph_path(robot, robot.rest_lengths, robot.nominal_positions, to, eq.positions, steps=8)
    assert t.stable.all() and not t.valid[-1] and not t.continuous
    # Rods: the same transition on a robot whose rods are too thick for the end shape.
    to = robot.full_rest_lengths(np.full(24, 0.2))
    x_to = tr.solve_equilibrium(robot, to).positions
    closest = min_rod_distance(robot, x_to)
    nominal = min_rod_distance(robot, robot.nominal_positions)
    assert closest < nominal  # the end shape brings two rods closer than nominal
    thick = robot.with_rules(rod_radius=(closest + nominal) / 4)  # 2r between the two
    t = morph_path(thick, robot.rest_lengths, robot.nominal_positions, to, x_to, steps=8)
    assert t.stable.all() and not t.valid[-1] and not t.continuous
    ok = morph_path(robot, robot.rest_lengths, robot.nominal_positions, to, x_to, steps=8)
    assert ok.valid.all() and ok.continuous


def test_the_route_through_nominal_replays_the_certificate(robot) -> None:
    from tensegrity_rs.morphing import certify

    a = np.array([[0.3, -0.2, 0.9]])
    h = [0.8 * numpy_width(robot.nominal_positions, a[0])]
    out = certify(robot, robot.rest_lengths[None], a, h)
    path, rest, x = out.path[0], out.rest_lengths[0], out.positions[0]
    assert out.fitted[0] and len(path) > 2
    # jump_ratio 1 fails any interpolation with uneven steps: the direct route is refused.
    args = (robot, robot.rest_lengths, robot.nominal_positions, rest, x)
    t = morph_path(*args, steps=4, jump_ratio=1.0, path=path)
    assert t.route == "via_nominal" and t.continuous and t.stable.all()
    np.testing.assert_array_equal(t.rest_lengths[-(len(path) - 1) :], path[1:])
    np.testing.assert_allclose(t.positions[-1], x, atol=1e-9)
    assert not morph_path(*args, steps=4, jump_ratio=1.0).continuous
    with pytest.raises(tr.TensegrityInputError, match="path"):
        morph_path(*args, path=path[:-1])  # does not end at rest_to


def test_box_overlap_is_exact_for_rotated_boxes() -> None:
    c = np.cos(np.pi / 4)
    rot = np.array([[c, c, 0], [-c, c, 0], [0, 0, 1.0]])
    unit = (np.zeros(3), np.eye(3), np.ones(3))
    # A 45-degree box whose corner reaches 1 + sqrt(2) along x.
    assert boxes_intersect(unit, (np.array([2.3, 0, 0]), rot, np.ones(3)))
    assert not boxes_intersect(unit, (np.array([2.5, 0, 0]), rot, np.ones(3)))


@pytest.mark.parametrize(
    ("positions", "normals", "widths", "message"),
    [
        ([[0, 0, 0], [0.3, 0, 0]], [[0, 0, 1], [0, 1, 0]], [0.4, 0.4], "intersect"),
        ([[0, 0, 0]], [[0, 0, 1]], [np.nan], "widths"),
        ([[0, 0, 0]], [[0, 0, 1]], [-0.1], "widths"),
        ([[0, 0, 0]], [[0, 0, 0]], [0.4], "normals"),
        ([[0, 0, 0]], [[0, 0, 1]], [0.4 + 0j], "widths.*complex"),
        ([[0, 0, 1j]], [[0, 0, 1]], [0.4], "positions.*complex"),
        ([[0, 0, 0]], [[0, 0, 1]], [0.4, 0.5], "positions/normals/widths"),
    ],
)
def test_bad_courses(positions, normals, widths, message) -> None:
    with pytest.raises(tr.TensegrityInputError, match=message):
        Course.from_arrays(positions, normals, widths)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda s: random_course(s, count=2.0), "count: must be an integer"),
        (lambda s: random_course(s, count=True), "count: must be an integer"),
        (lambda s: random_course(s, seed=-1), "seed: must be an integer"),
        (lambda s: random_course(s, seed=0.5), "seed: must be an integer"),
        (lambda s: run_course(s, preset_course(s), steps=1.5), "steps: must be an integer"),
        (lambda s: run_course(s, preset_course(s), frames_per_segment=0), "frames_per_segment"),
        (
            lambda s: morph_path(s, s.rest_lengths, s.nominal_positions, s.rest_lengths, None, 0),
            "steps",
        ),
    ],
)
def test_integer_arguments_follow_the_rule(robot, call, message) -> None:
    with pytest.raises(tr.TensegrityInputError, match=message):
        call(robot)
    assert len(random_course(robot, count=np.int64(2), seed=np.uint8(3)).openings) == 2


def test_a_path_with_one_point_is_an_error() -> None:
    with pytest.raises(tr.TensegrityInputError, match="two distinct points"):
        Course.from_arrays([[0, 0, 0]], [[0, 0, 1]], [0.4], lead=0.0)
    with pytest.raises(tr.TensegrityInputError, match="name"):
        preset_course(tr.six_bar(), "nowhere")


def test_an_elongated_robot_enters_and_leaves_along_the_plates() -> None:
    # The three-prism is three times longer than its narrowest width: its placements differ
    # across the gaps, and travelling straight between them used to cut through the plates.
    from conftest import three_prism
    from tensegrity_rs.morphing import actuator_bounds, pool_proposer

    prism = three_prism()
    pool = tr.generate_pool(prism, 300, spread=0.2, progress=False)

    def narrowest(a: np.ndarray) -> np.ndarray:
        return tr.narrowest_along(pool.positions, a, pool.usable)

    course = random_course(prism, 4, 0, (0.25, 0.9), narrowest=narrowest)
    result = run_course(prism, course, pool_proposer(pool), steps=6, frames_per_segment=12,
                        bounds=actuator_bounds(prism, 0.2))  # fmt: skip
    assert result.passed
    boxes = [b for k in range(len(course.openings)) for b in course.plates(k)]
    points = np.linspace(0, 1, 7)[:, None, None]
    i, j = prism.members[:, 0], prism.members[:, 1]
    for frame in result.frames:
        along = ((1 - points) * frame[i] + points * frame[j]).reshape(-1, 3)
        assert not any(points_in_box(along, box).any() for box in boxes)
