"""Windows: certificates checked by an independent numpy replay, a rectangle as two slabs,
outlines and course files refused with the field named, a window course end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import tensegrity_rs as tr
from tensegrity_rs.course import points_in_box, preset_course, run_course
from tensegrity_rs.morphing import actuator_bounds, certify
from tensegrity_rs.scene import read_scene, scene_data, write_scene
from tensegrity_rs.windows import (
    Window,
    best_turn,
    certify_windows,
    check_outline,
    passing_scale,
    turned,
)

HALL = Path(__file__).resolve().parent.parent / "examples" / "hall.toml"


def numpy_inside(x: np.ndarray, window: Window, t: np.ndarray) -> float:
    """Largest face violation of nodes x (n, 3), body frame, moved by t onto the window."""
    a, b = window.faces()
    return float(((x + t) @ a.T - b).max())


def random_windows(robot, count: int, fraction: float, seed: int) -> list[Window]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        if k % 2:
            t = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 8))))
            gaps = np.diff(np.concatenate([t, [t[0] + 2 * np.pi]]))
            if gaps.max() >= 0.9 * np.pi:
                t = np.linspace(0, 2 * np.pi, 5, endpoint=False)
            shape = np.stack([1.3 * np.cos(t), np.sin(t)], axis=1)
        else:
            shape = np.array([[1.4, -1], [1.4, 1], [-1.4, 1], [-1.4, -1]])
        probe = Window(np.zeros(3), rng.standard_normal(3), shape, up=rng.standard_normal(3))
        scale = fraction * passing_scale(robot, probe)
        out.append(Window(np.zeros(3), probe.normal, scale * shape, up=probe.up))
    return out


@pytest.fixture(scope="module")
def certified(robot):
    bounds = actuator_bounds(robot)
    windows = random_windows(robot, 8, 0.85, 3)
    proposals = np.tile(robot.rest_lengths, (len(windows), 1))
    return windows, certify_windows(robot, proposals, windows, bounds=bounds), bounds


def test_window_certificates_hold_under_an_independent_replay(robot, certified) -> None:
    windows, out, bounds = certified
    assert out.fitted.sum() >= 7, out  # 85% of the passing size needs morphing
    actuated = robot.actuated_indices
    passive = np.setdiff1d(np.arange(robot.num_members), actuated)
    cables = ~robot.is_rod
    i, j = robot.members[:, 0], robot.members[:, 1]
    for k, w in enumerate(windows):
        assert numpy_inside(robot.nominal_positions, w, np.zeros(3)) > 0  # needs morphing
        if not out.fitted[k]:
            continue
        path = out.path[k]
        np.testing.assert_array_equal(path[0], robot.rest_lengths)
        x = robot.nominal_positions
        for rest in path:
            assert ((rest[actuated] >= bounds[0]) & (rest[actuated] <= bounds[1])).all()
            np.testing.assert_array_equal(rest[passive], robot.rest_lengths[passive])
            eq = tr.solve_equilibrium(robot, rest, x)
            assert eq.converged and eq.stable
            x = eq.positions
            lengths = np.linalg.norm(x[i] - x[j], axis=1)
            assert (lengths[cables] >= rest[cables] * (1 - 1e-12)).all(), "a cable pushes"
        np.testing.assert_allclose(x, out.positions[k], atol=1e-8)
        # Every node inside every face after the stated translation, by the stated excess.
        t = out.translation[k]
        assert abs(t @ w.normal) < 1e-12, "the translation lies in the wall's plane"
        violation = numpy_inside(out.positions[k], w, t)
        assert violation <= 0 and violation == pytest.approx(out.excess[k], abs=1e-12)
        assert out.clearance[k] == pytest.approx(-2 * violation, abs=1e-12)


def test_a_rectangle_window_is_its_two_slabs(robot, random_rest) -> None:
    eq = tr.solve_equilibrium(robot, random_rest)
    x = eq.positions[eq.converged & eq.stable]
    ay, az = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    hy, hz = float(np.median(tr.width(x, ay))), float(np.median(tr.width(x, az)))
    w = Window.rectangle(np.zeros(3), [1.0, 0.0, 0.0], hy, hz)  # u = up x normal = y
    excess, _ = w.excess(x)
    slabs = np.maximum((tr.width(x, ay) - hy) / 2, (tr.width(x, az) - hz) / 2)
    np.testing.assert_allclose(excess, slabs, atol=1e-12)
    # Fits the window exactly when it fits both slabs.
    both = tr.fits(x, ay, hy) & tr.fits(x, az, hz)
    assert both.any() and not both.all()
    np.testing.assert_array_equal(excess <= 0, both)
    # A certificate for the rectangle passes both slabs; the slab alone does not.
    h = (0.93 * tr.width(robot.nominal_positions, ay), 0.95 * tr.width(robot.nominal_positions, az))
    w = Window.rectangle(np.zeros(3), [1.0, 0.0, 0.0], *h)
    out = certify_windows(robot, robot.rest_lengths[None], [w])
    widths = [tr.width(out.positions[0], a) for a in (ay, az)]
    assert out.fitted[0] and widths[0] <= h[0] and widths[1] <= h[1]
    assert out.clearance[0] == pytest.approx(min(h[0] - widths[0], h[1] - widths[1]), abs=1e-12)
    one = certify(robot, robot.rest_lengths[None], ay[None], [h[0]])
    assert one.fitted[0] and tr.width(one.positions[0], az) > h[1]


def test_the_wall_is_solid_outside_the_outline_and_open_inside() -> None:
    outline = [[0.3, -0.2], [0.1, 0.3], [-0.3, 0.1], [-0.2, -0.25]]
    w = Window([1.0, 2.0, 0.5], [1.0, 0.5, 0.2], outline,
               thickness=0.05, extent=0.6)  # fmt: skip
    uv = np.random.default_rng(0).uniform(-0.6, 0.6, (4000, 2))
    uv = uv[np.linalg.norm(uv, axis=1) <= 0.6]
    points = w.position + uv @ w.axes + 0.02 * w.normal  # inside the wall's thickness
    solid = np.zeros(len(points), bool)
    for box in w.boxes():
        solid |= points_in_box(points, box)
    a, b = w.faces()
    hole = ((points - w.position) @ a.T < b).all(axis=1)
    np.testing.assert_array_equal(solid, ~hole)
    assert not any(points_in_box(points + 0.04 * w.normal, box).any() for box in w.boxes())


@pytest.mark.parametrize(
    ("outline", "message"),
    [
        ([[0, 0], [1, 0]], "needs 3 to 32 vertices"),
        ([[1, 1], [-1, 1], [-1, -1], [1, 1], [1, -1]], "vertices 0 and 3 are the same point"),
        ([[1, 1], [-1, -1], [-1, 1], [1, -1]], "is not a simple polygon"),
        ([[-1, 0], [0, 0], [1, 0]], "zero area"),
        ([[1, 1], [0, 0.2], [-1, 1], [-1, -1], [1, -1]], "convex outline"),
        ([[1, 1], [0, 1], [-1, 1], [-1, -1], [1, -1]], "on a line"),
        ([[2, 1], [1, 1], [1, 2]], "(0, 0) in its coordinates"),
        ([[1, np.nan], [-1, 1], [0, -1]], "finite"),
        ([1, 2, 3], "shape (V, 2)"),
    ],
)
def test_bad_outlines_name_the_field(outline, message) -> None:
    with pytest.raises(tr.TensegrityInputError, match=r"^outline: .*" + _escape(message)):
        check_outline(outline)


def _escape(text: str) -> str:
    import re

    return re.escape(text)


def test_bad_windows() -> None:
    square = [[1, 1], [-1, 1], [-1, -1], [1, -1]]
    with pytest.raises(tr.TensegrityInputError, match="up: is parallel to the normal"):
        Window(np.zeros(3), [0, 0, 1.0], square, up=[0, 0, 2.0])
    with pytest.raises(tr.TensegrityInputError, match="normal"):
        Window(np.zeros(3), [0, 0, 0.0], square)
    with pytest.raises(tr.TensegrityInputError, match="thickness"):
        Window(np.zeros(3), [0, 0, 1.0], square, thickness=0)
    with pytest.raises(tr.TensegrityInputError, match="height"):
        Window.rectangle(np.zeros(3), [0, 0, 1.0], 0.4, -1)


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_scene_files_round_trip(robot, tmp_path, suffix) -> None:
    course = preset_course(robot, "windows")
    back = read_scene(write_scene(course, tmp_path / f"w{suffix}", "six-bar"))
    assert back.structure == "six-bar"
    assert scene_data(back.course, "six-bar") == scene_data(course, "six-bar")
    for got, want in zip(back.course.openings, course.openings):
        assert type(got) is type(want)
        for first, second in zip(back.course.plates(0), course.plates(0)):
            for p, q in zip(first, second):
                np.testing.assert_array_equal(p, q)
        np.testing.assert_array_equal(got.position, want.position)


GOOD = {
    "path": [[-2, 0, 0], [2, 0, 0], [4, 2, 0]],
    "obstacles": [
        {"type": "plates", "position": [0, 0, 0], "normal": [0, 0, 1], "width": 0.44},
        {"type": "window", "position": [2, 0, 0], "normal": [1, 0, 0], "width": 0.5,
         "height": 0.5},
    ],
}  # fmt: skip


def _with(change) -> dict:
    data = json.loads(json.dumps(GOOD))
    change(data)
    return data


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.update(path=[]), "scene.json: path: needs at least two distinct waypoints"),
        (lambda d: d.update(path=[[1, 0, 0], [1, 0, 0]]), "path: needs at least two distinct"),
        (lambda d: d.pop("path"), "scene.json: path: is required"),
        (lambda d: d.update(path=[[0, 0], [1, 0]]), "path[0]: needs 3 coordinates"),
        (lambda d: d.update(colour="red"), "scene.json: colour: unknown key"),
        (lambda d: d.update(obstacles=[]), "obstacles: must be a nonempty list"),
        (
            lambda d: d["obstacles"][1].update(outline=[[1, 1], [-1, -1], [-1, 1], [1, -1]]),
            "obstacles[1].outline: give either outline or width",
        ),
        (
            lambda d: (
                d["obstacles"][1].pop("width"),
                d["obstacles"][1].pop("height"),
                d["obstacles"][1].update(outline=[[1, 1], [-1, -1], [-1, 1], [1, -1]]),
            ),
            "scene.json: obstacles[1]: outline: edges 0 and 2 cross (the outline is not a simple",
        ),
        (
            lambda d: (
                d["obstacles"][1].pop("width"),
                d["obstacles"][1].pop("height"),
                d["obstacles"][1].update(outline=[[1, 1], [0, 0.1], [-1, 1], [-1, -1], [1, -1]]),
            ),
            "obstacles[1]: outline: is not convex",
        ),
        (
            lambda d: d["obstacles"][0].update(position=[-3, 0, 0]),
            "obstacles[0].position: lies behind the start of the path",
        ),
        (
            lambda d: d["obstacles"][0].update(position=[-2, 0, 0]),
            "obstacles[0].position: lies behind the start of the path (or on it)",
        ),
        (
            lambda d: d["obstacles"][1].update(position=[5, 3, 0]),
            "obstacles[1].position: lies beyond the end of the path",
        ),
        (
            lambda d: d["obstacles"][0].update(position=[0, 0.5, 0]),
            "obstacles[0].position: is 0.5 from the path",
        ),
        (
            lambda d: d["obstacles"][0].update(position=[3, 1, 0]),
            "obstacles[1].position: is met before obstacles[0]",
        ),
        (
            lambda d: d["obstacles"][1].update(normal=[0, 1, 0], position=[1, 0, 0]),
            "obstacles[1].normal: the path runs along the window's wall",
        ),
        (lambda d: d["obstacles"][0].update(widht=0.4), "obstacles[0].widht: unknown key"),
        (lambda d: d["obstacles"][0].update(type="door"), "obstacles[0].type: must be 'plates'"),
        (
            lambda d: d["obstacles"][0].update(width=-1),
            "obstacles[0].width: must be finite and > 0",
        ),
        (lambda d: d["obstacles"][0].update(width=True), "obstacles[0].width: must be a number"),
        (lambda d: d["obstacles"][0].update(normal=[0, 0, 0]), "obstacles[0].normal: is the zero"),
        (
            lambda d: d["obstacles"][1].update(position=[0.1, 0, 0]),
            "obstacles: openings: the plates of openings 0 and 1 intersect",
        ),
    ],
)
def test_bad_scene_files_name_the_field(tmp_path, change, message) -> None:
    f = tmp_path / "scene.json"
    f.write_text(json.dumps(_with(change)))
    with pytest.raises(tr.TensegrityInputError, match=_escape(message)):
        read_scene(f)


def test_bad_toml_and_unknown_formats(tmp_path) -> None:
    f = tmp_path / "scene.toml"
    f.write_text("path = [[0, 0, 0]\n")
    with pytest.raises(tr.TensegrityInputError, match="scene.toml: not valid toml"):
        read_scene(f)
    f = tmp_path / "scene.yaml"
    f.write_text("{}")
    with pytest.raises(tr.TensegrityInputError, match="must end in .json or .toml"):
        read_scene(f)
    f = tmp_path / "scene.toml"
    f.write_text('path = [[-1, 0, 0], [1, 0, 0]]\n[[obstacles]]\ntype = "window"\n'
                 'position = [0, 0, 0]\nnormal = [1, 0, 0]\n'
                 'outline = [[1, 1], [-1, 1]]\n')  # fmt: skip
    with pytest.raises(
        tr.TensegrityInputError, match=r"scene.toml: obstacles\[0\]: outline: needs 3"
    ):
        read_scene(f)


def test_a_course_file_with_windows_runs_end_to_end(robot, tmp_path, capsys) -> None:
    from tensegrity_rs.cli import main

    scene = read_scene(HALL)
    result = run_course(robot, scene.course, steps=6, frames_per_segment=8,
                        bounds=actuator_bounds(robot))  # fmt: skip
    assert result.passed
    for r in result.openings:
        o = scene.course.openings[r.index]
        world = r.morph.positions[0] + r.placement
        if isinstance(o, Window):  # placed inside the window's prism, in its wall's plane
            assert numpy_inside(world - o.position, o, np.zeros(3)) <= 0
            assert abs((world.mean(axis=0) - o.position) @ o.normal) < 1e-9
    boxes = [b for k in range(len(scene.course.openings)) for b in scene.course.plates(k)]
    t = np.linspace(0, 1, 7)[:, None, None]
    i, j = robot.members[:, 0], robot.members[:, 1]
    for frame in result.frames:
        along = ((1 - t) * frame[i] + t * frame[j]).reshape(-1, 3)
        assert not any(points_in_box(along, box).any() for box in boxes)
    # The frames follow the bent path from y = 0 to y = 1.8.
    centres = result.frames.mean(axis=1)
    assert abs(centres[0, 1]) < 1e-9 and centres[:, 1].max() > 1.75
    capsys.readouterr()
    code = main(["course", "--scene", str(HALL), "--no-animation", "--out", str(tmp_path)])
    table = capsys.readouterr().out
    assert code == 0 and table.count("| window |") == 2 and "| plates |" in table
    assert (tmp_path / "hall-opening-2.png").exists()


def test_a_turned_certificate_places_the_turned_robot_in_the_window(robot) -> None:
    # Too small for the nominal shape whichever way it translates, not once it turns.
    w = Window.rectangle([0.3, 0.0, 0.2], [1.0, 0.2, 0.1], 0.58, 0.41, up=[0.0, 0.3, 1.0])
    x = robot.nominal_positions
    assert w.excess(x + w.position)[0] > 0
    rotation, excess = best_turn(x, w)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert excess < w.excess(x + w.position)[0]
    out = certify_windows(robot, robot.rest_lengths[None], [turned(w, rotation)])
    assert out.fitted[0]
    world = out.positions[0] @ rotation.T + w.position + rotation @ out.translation[0]
    assert numpy_inside(world - w.position, w, np.zeros(3)) <= 0


def test_the_course_command_refuses_a_bad_file_in_one_line(tmp_path, capsys) -> None:
    from tensegrity_rs.cli import main

    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_with(lambda d: d["obstacles"][0].update(position=[-3, 0, 0]))))
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(["course", "--scene", str(bad), "--no-animation", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.json: obstacles[0].position: lies behind" in err
    assert not out.exists(), "nothing written"


def test_a_course_built_in_python_checks_its_waypoints_too(robot) -> None:
    # The same rules as a course file: a window beside the path is not passed by walking
    # past it, and start and end are the path's own.
    from tensegrity_rs.course import Course

    c = preset_course(robot, "windows")
    beside = c.path + np.array([0.0, 5.0, 0.0])
    with pytest.raises(tr.TensegrityInputError, match=r"obstacles\[0\].position: is 5 from"):
        Course(c.openings, beside[0], beside[-1], waypoints=beside)
    with pytest.raises(tr.TensegrityInputError, match="start/end: must be the first and last"):
        Course(c.openings, c.path[0] - 1, c.path[-1], waypoints=c.path)
    assert Course(c.openings, c.path[0], c.path[-1], waypoints=c.path).path.shape == c.path.shape


def test_scene_files_keep_normals_exactly(robot, tmp_path) -> None:
    # Unit normals of every direction read back bit for bit (no renormalising by an ulp).
    course = preset_course(robot, "slots")
    for suffix in (".json", ".toml"):
        back = read_scene(write_scene(course, tmp_path / f"s{suffix}")).course
        for got, want in zip(back.openings, course.openings):
            assert got.normal.tolist() == want.normal.tolist()
    # A normal that is not unit is still normalised.
    f = tmp_path / "scene.json"
    f.write_text(json.dumps(_with(lambda d: d["obstacles"][1].update(normal=[3.0, 0, 0]))))
    assert read_scene(f).course.openings[1].normal.tolist() == [1.0, 0.0, 0.0]


def test_a_json_key_given_twice_is_refused(tmp_path) -> None:
    f = tmp_path / "dup.json"
    good = json.dumps(GOOD)
    f.write_text(good)
    assert read_scene(f).course.openings[1].size() == "rectangle 0.500 x 0.500"
    f.write_text(good.replace('"width": 0.5,', '"width": 0.5, "width": 0.01,'))
    with pytest.raises(
        tr.TensegrityInputError, match=_escape("dup.json: obstacles[1].width: key given twice")
    ):
        read_scene(f)
    f.write_text(good.replace('{"path"', '{"name": "a", "name": "b", "path"'))
    with pytest.raises(tr.TensegrityInputError, match=_escape("dup.json: name: key given twice")):
        read_scene(f)


BIG_INT = int("9" * 400)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda d: d["obstacles"][1].update(width=1e160),
            "obstacles[1].width: must be at most 1e+09",
        ),
        (
            lambda d: d["obstacles"][1].update(width=1e-170),
            "obstacles[1].width: must be from 1e-09",
        ),
        (
            lambda d: d["obstacles"][1].update(height=BIG_INT),
            "obstacles[1].height: must be at most",
        ),
        (lambda d: d["obstacles"][0].update(width=2e-10), "obstacles[0].width: must be from 1e-09"),
        (lambda d: d["obstacles"][1].update(thickness=1e10), "obstacles[1].thickness: must be at"),
        (lambda d: d.update(plate_size=1e-12), "plate_size: must be from 1e-09 to 1e+09"),
        (lambda d: d["path"][2].__setitem__(0, BIG_INT), "path[2]: must be at most 1e+09"),
        (lambda d: d["path"][2].__setitem__(0, -2e9), "path[2]: must be at most 1e+09"),
        (lambda d: d["obstacles"][1].update(normal=[1e300, 0, 0]), "obstacles[1].normal[0]: must"),
        (
            lambda d: (
                d["obstacles"][1].pop("width"),
                d["obstacles"][1].pop("height"),
                d["obstacles"][1].update(outline=[[1e-10, 1e-10], [-1e-10, 1e-10], [0, -1e-10]]),
            ),
            "obstacles[1]: outline: is 2e-10 across, less than 1e-09",
        ),
    ],
)
def test_numbers_out_of_range_name_the_field(tmp_path, change, message) -> None:
    f = tmp_path / "scene.json"
    f.write_text(json.dumps(_with(change)))
    with pytest.raises(tr.TensegrityInputError, match="^scene.json: .*" + _escape(message)):
        read_scene(f)


def test_windows_refuse_sizes_out_of_range_and_judge_shapes_by_scale() -> None:
    for size in (1e160, 1e200, 1e-170, 1e10, 1e-10):
        with pytest.raises(tr.TensegrityInputError, match=r"^width: must be from 1e-09 to 1e\+09"):
            Window.rectangle([0, 0, 0], [1, 0, 0], size, size)
    with pytest.raises(tr.TensegrityInputError, match=r"^position: coordinates must be at most"):
        Window.rectangle([1e10, 0, 0], [1, 0, 0], 0.5, 0.5)
    with pytest.raises(tr.TensegrityInputError, match=r"^extent: must be from 1e-09"):
        Window.rectangle([0, 0, 0], [1, 0, 0], 0.5, 0.5, extent=1e-12)
    with pytest.raises(tr.TensegrityInputError, match=r"^outline: coordinates must be at most"):
        check_outline([[2e9, 1], [-1, 1], [0, -1]])
    # The same square at the extremes of the range passes; tolerances scale with it.
    square = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)
    for scale in (1e-9, 1e-3, 1.0, 1e8):
        np.testing.assert_array_equal(check_outline(scale * square), scale * square)
        with pytest.raises(tr.TensegrityInputError, match="is not a simple polygon"):
            check_outline(scale * square[[0, 2, 1, 3]])
        with pytest.raises(tr.TensegrityInputError, match="has zero area"):
            check_outline(scale * np.array([[-1, 0], [0, 0], [1, 0]]))
    # A unit triangle far from the origin is a triangle that misses the window's position.
    far = np.array([[0, 0], [1, 0], [0, 1]]) + 1e8
    with pytest.raises(tr.TensegrityInputError, match=_escape("(0, 0) in its coordinates")):
        check_outline(far)


def test_turned_refuses_a_reflection() -> None:
    w = Window.rectangle([0, 0, 0], [1, 0, 0], 0.5, 0.4)
    np.testing.assert_array_equal(turned(w, np.eye(3)).normal, w.normal)
    with pytest.raises(
        tr.TensegrityInputError, match=r"^rotation: has determinant -1, a reflection"
    ):
        turned(w, np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(tr.TensegrityInputError, match=r"^rotation: must be a \(3, 3\) rotation"):
        turned(w, 2 * np.eye(3))


def test_window_study_refuses_a_string_of_sizes(robot) -> None:
    from tensegrity_rs.windows import window_study

    for bad in ("0.9", 0.9):
        with pytest.raises(tr.TensegrityInputError, match=r"^fractions: must be a sequence"):
            window_study(robot, bad, count=2)
