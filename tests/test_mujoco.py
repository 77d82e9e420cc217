"""MuJoCo bridge: the MJCF model's statics are ours exactly, simulation settles to our
equilibria, a course replay passes slowly and fails or deviates when absurdly fast."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import tensegrity_rs as tr
import tensegrity_rs.mujoco as tm  # imports without MuJoCo
from conftest import numpy_forces
from tensegrity_rs.course import Course, preset_course, run_course
from tensegrity_rs.morphing import pool_proposer
from tensegrity_rs.windows import Window

try:
    mujoco = tm._mujoco()  # as the module imports it (headless: through EGL)
except ImportError:
    mujoco = None
needs_mujoco = pytest.mark.skipif(mujoco is None, reason="pip install tensegrity_rs[mujoco]")


def numpy_pairwise(x: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(x[..., :, None, :] - x[..., None, :, :], axis=-1)
    i, j = np.triu_indices(x.shape[-2], 1)
    return d[..., i, j]


@pytest.fixture(scope="module")
def slots(robot):
    return run_course(robot, preset_course(robot, "slots"), steps=10, frames_per_segment=2)


@pytest.fixture(scope="module")
def one(robot):
    """The slots course's second opening alone (the vertical slot): quick replays."""
    full = preset_course(robot, "slots")
    o = full.openings[1]
    course = Course.from_arrays([o.position], [o.normal], [o.width], lead=1.5,
                                plate_size=full.plate_size,
                                plate_thickness=full.plate_thickness)  # fmt: skip
    return run_course(robot, course, steps=10, frames_per_segment=2)


@needs_mujoco
def test_the_module_does_not_shadow_the_mujoco_package() -> None:
    # Our module shares its last name with the package it imports; absolute imports keep
    # them apart.
    assert tm._mujoco() is mujoco and hasattr(tm._mujoco(), "MjModel")
    assert tm.__name__ == "tensegrity_rs.mujoco" and mujoco.__file__ != tm.__file__
    code = "import tensegrity_rs.mujoco as t; print(t._mujoco().__name__, t._mujoco().MjModel)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)  # fmt: skip
    assert out.stdout.startswith("mujoco ")


def test_without_mujoco_the_package_works_and_the_replay_says_how_to_install(robot) -> None:
    # sys.modules["mujoco"] = None makes "import mujoco" fail, as where it is not installed.
    code = """
import sys
sys.modules["mujoco"] = None
import tensegrity_rs as tr
from tensegrity_rs import mujoco as tm
from tensegrity_rs.course import Course, preset_course, run_course
from tensegrity_rs.morphing import pool_proposer
s = tr.six_bar()
assert tr.solve_equilibrium(s, s.rest_lengths).converged
assert tm.to_mjcf(s).count("<spatial") == 30  # writing the model needs no MuJoCo
r = run_course(s, preset_course(s), steps=2, frames_per_segment=1)
try:
    tm.replay_course(r, 1.0)
except ImportError as e:
    print(e)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)  # fmt: skip
    assert "pip install 'tensegrity_rs[mujoco]'" in out.stdout


@needs_mujoco
def test_mjcf_loads_with_one_body_and_tendon_per_node_and_member(robot) -> None:
    model = mujoco.MjModel.from_xml_string(tm.to_mjcf(robot))
    assert (model.nbody, model.njnt, model.ntendon) == (13, 12, 30)  # world + 12 nodes
    assert np.allclose(model.opt.gravity, 0)
    np.testing.assert_array_equal(model.tendon_stiffness, robot.stiffness)
    np.testing.assert_array_equal(model.tendon_lengthspring[:, 0], robot.rest_lengths)
    np.testing.assert_array_equal(model.tendon_lengthspring[:, 1], robot.rest_lengths)
    tension_only = mujoco.MjModel.from_xml_string(tm.to_mjcf(robot, cables="tension_only"))
    cable = ~robot.is_rod
    assert (tension_only.tendon_lengthspring[cable, 0] == 0).all()
    np.testing.assert_array_equal(tension_only.tendon_lengthspring[robot.is_rod, 0],
                                  robot.rest_lengths[robot.is_rod])  # fmt: skip


@needs_mujoco
def test_mujoco_forces_are_our_force_law_and_vanish_at_our_equilibrium(robot, random_rest) -> None:
    """Exact statics, no simulation: tendon lengths are member lengths, MuJoCo's passive
    forces are the independent numpy forces anywhere, and qacc = 0 at our equilibrium."""
    eq = tr.solve_equilibrium(robot, random_rest[:8])
    rng = np.random.default_rng(3)
    for rest, x in zip(random_rest[:8], eq.positions):
        for positions, at_rest in ((x, True), (x + 0.01 * rng.standard_normal(x.shape), False)):
            model = tm.load_model(robot, rest, positions=positions)
            data = mujoco.MjData(model)
            mujoco.mj_forward(model, data)
            i, j = robot.members.T
            lengths = np.linalg.norm(positions[i] - positions[j], axis=1)
            np.testing.assert_allclose(data.ten_length, lengths, rtol=0, atol=1e-12)
            f = data.qfrc_passive.reshape(-1, 6)[:, :3]  # at rest: no damping force
            np.testing.assert_allclose(f, numpy_forces(robot, positions, rest), atol=1e-9)
            if at_rest:
                # net force at most our solver's tolerance (1e-9), over the node mass
                assert np.abs(data.qacc).max() < 1e-8 / tm.NODE_MASS


@needs_mujoco
def test_settling_agrees_with_our_equilibria_on_random_rest_lengths(robot) -> None:
    rng = np.random.default_rng(11)
    rest = robot.full_rest_lengths(rng.uniform(0.2, 0.3, (200, 24)))
    ours = tr.solve_equilibrium(robot, rest)
    assert ours.ok.all()
    theirs = tm.settle(robot, rest, time_constants=30)
    error = np.abs(numpy_pairwise(theirs) - numpy_pairwise(ours.positions)).max(axis=1)
    assert error.max() < 1e-4
    # No cable is slack there, so the tension-only dead band gives the same equilibria.
    i, j = robot.members.T
    lengths = np.linalg.norm(ours.positions[:, i] - ours.positions[:, j], axis=-1)
    assert (lengths[:, ~robot.is_rod] > rest[:, ~robot.is_rod]).all()
    dead_band = tm.settle(robot, rest[:20], time_constants=30, cables="tension_only")
    error = np.abs(numpy_pairwise(dead_band) - numpy_pairwise(ours.positions[:20])).max()
    assert error < 1e-4


def test_time_scales_are_the_stiffness_matrix_modes(robot) -> None:
    t = tm.time_scales(robot, node_mass=0.2, damping_ratio=0.5)
    eig = np.linalg.eigvalsh(
        tr.stiffness_matrix(robot, robot.nominal_positions, robot.rest_lengths)
    )
    assert t.omega_min == pytest.approx(np.sqrt(eig[6] / 0.2))
    assert t.omega_max == pytest.approx(np.sqrt(eig[-1] / 0.2))
    assert t.damping == pytest.approx(2 * 0.5 * 0.2 * t.omega_min)  # zeta = c / (2 m omega)


@needs_mujoco
def test_slow_replay_passes_and_ends_certified(slots) -> None:
    replay = tm.replay_course(slots, 0.05)
    assert replay.passed and all(o.certified and o.contacts == 0 for o in replay.openings)
    assert max(o.end_error for o in replay.openings) < replay.tolerance
    # Deviation is the damped lag behind the plan: about proportional to speed, small here.
    assert max(o.deviation for o in replay.openings) < 0.02
    # The morph takes the planned change at the speed: time = sum of step changes / speed.
    for o, run in zip(replay.openings, slots.openings):
        change = np.abs(np.diff(run.transition.rest_lengths, axis=0)).max(axis=1).sum()
        assert o.morph_time == pytest.approx(change / 0.05, rel=0.05)


def test_the_export_takes_the_structures_cable_law() -> None:
    # No MuJoCo needed to write the model: a tension-only robot's cables get the dead band.
    s = tr.six_bar()
    assert 'springlength="0 0.25"' not in tm.to_mjcf(s)
    loose = s.with_cable_law("tension_only")
    assert tm.to_mjcf(loose).count('springlength="0 0.25"') == 24
    assert 'springlength="0 0.25"' not in tm.to_mjcf(loose, cables="linear")


@needs_mujoco
def test_windows_course_replays_through_every_wall(robot) -> None:
    # Windows own one box per edge and the path has waypoints between obstacles.
    result = run_course(robot, preset_course(robot, "windows"), steps=10, frames_per_segment=2)
    replay = tm.replay_course(result, 0.1)
    assert replay.passed and len(replay.openings) == len(result.openings)
    assert all(o.certified and o.contacts == 0 for o in replay.openings)
    # Too fast and lightly damped it swings into the walls: contacts are the windows' own.
    light = tm.replay_course(result, 1e4, damping_ratio=0.1)
    windows = [k for k, o in enumerate(result.course.openings) if isinstance(o, Window)]
    assert windows and not light.passed
    assert all(light.openings[k].contacts > 0 for k in windows)


@needs_mujoco
def test_a_replay_never_lets_a_cable_push(robot) -> None:
    # A pool configuration for the vertical slot, reached fast: rest lengths jump ahead of
    # the cables, which go slack for a moment. A real cable then goes limp; a linear spring
    # pushes, so with linear cables that opening must not pass.
    full = preset_course(robot, "slots")
    o = full.openings[1]
    course = Course.from_arrays([o.position], [o.normal], [o.width], lead=1.5,
                                plate_size=full.plate_size,
                                plate_thickness=full.plate_thickness)  # fmt: skip
    pool = tr.generate_pool(robot, 300, spread=0.1, seed=0, progress=False)
    result = run_course(robot, course, pool_proposer(pool), steps=10, frames_per_segment=2)
    assert robot.cable_law == "linear"
    robot_replay = tm.replay_course(result, 41.0)  # the robot's cables by default
    spring_replay = tm.replay_course(result, 41.0, cables="linear")
    assert robot_replay.cables == "tension_only" and spring_replay.cables == "linear"
    for replay in (robot_replay, spring_replay):
        assert replay.openings[0].slack and replay.openings[0].certified
    assert robot_replay.passed and not robot_replay.openings[0].pushed
    assert spring_replay.openings[0].pushed and not spring_replay.passed
    assert "True (pushed)" in spring_replay.table()
    # Slowly every cable stays taut and both laws pass.
    slow = tm.replay_course(result, 0.05, cables="linear")
    assert slow.passed and not slow.openings[0].slack


@needs_mujoco
def test_absurd_speed_deviates_and_lightly_damped_fails(one) -> None:
    slow = tm.replay_course(one, 0.05)
    fast = tm.replay_course(one, 1e4)
    assert slow.passed
    assert fast.openings[0].deviation > 4 * slow.openings[0].deviation
    light = tm.replay_course(one, 1e4, damping_ratio=0.1)
    assert not light.passed
    assert light.openings[0].contacts > 0 and light.openings[0].penetration > 0


@needs_mujoco
def test_replay_and_export_refuse_bad_input(robot, slots) -> None:
    err = tr.TensegrityInputError
    for speed in (0, -1.0, float("nan"), float("inf")):
        with pytest.raises(err, match="speed"):
            tm.replay_course(slots, speed)
    with pytest.raises(err, match="result"):
        tm.replay_course(robot, 1.0)
    with pytest.raises(err, match="rest_lengths"):
        tm.to_mjcf(robot, -robot.rest_lengths)  # MuJoCo reads < 0 as "from the pose"
    with pytest.raises(err, match="rest_lengths"):
        tm.to_mjcf(robot, robot.rest_lengths[:5])
    with pytest.raises(err, match="cables"):
        tm.to_mjcf(robot, cables="slack")
    with pytest.raises(err, match="node_mass"):
        tm.to_mjcf(robot, node_mass=0)
    with pytest.raises(err, match="plates"):
        tm.to_mjcf(robot, plates=[(np.zeros(3), np.eye(3), -np.ones(3))])
    # What MuJoCo itself rejects is named as the structure's model (here: a body lighter
    # than MuJoCo's smallest mass).
    with pytest.raises(err, match="structure: MuJoCo rejects"):
        tm.to_mjcf(robot, node_mass=1e-30)
    with pytest.raises(err, match="fastest: must be at least slowest"):
        tm.fastest_speed(slots, slowest=10.0, fastest=1.0)
    with pytest.raises(err, match="rest_lengths: needs at least one"):
        tm.settle(robot, np.zeros((0, 30)))
    with pytest.raises(err, match="structure: must be a tensegrity_rs.Structure"):
        tm.settle(5, robot.rest_lengths)


@needs_mujoco
def test_fastest_speed_brackets_the_first_failure(one) -> None:
    found = tm.fastest_speed(one, slowest=0.05, factor=8, fastest=3.2, refine=1,
                             damping_ratio=0.1)  # fmt: skip
    assert found.passing is not None and found.failing is not None
    assert found.passing < found.failing <= 3.2
    assert found.replay.passed and found.replay.speed == found.passing
    assert [t[0] for t in found.tried][:2] == [0.05, 0.4]
    assert dict(found.tried)[found.failing] is False
    assert not tm.replay_course(one, found.failing, damping_ratio=0.1).passed  # deterministic
    # Critically damped, this opening passes every speed of the ladder.
    found = tm.fastest_speed(one, slowest=0.4, factor=8, fastest=3.2)
    assert (found.passing, found.failing) == (3.2, None)
    # The report of a search (the demo's and `tensegrity course --mujoco fastest`).
    lines, replay = tm.course_report(one, None, damping_ratio=0.1, slowest=0.05, factor=8,
                                     fastest=3.2, refine=1)  # fmt: skip
    assert replay.passed and f"{replay.speed:.3g} rest length/s" in lines[0]
    assert "fails" in lines[0] and "opening 0 end error" in lines[0]


@needs_mujoco
def test_render_frames_writes_images(one, tmp_path) -> None:
    from PIL import Image

    replay = tm.replay_course(one, 1.0)
    paths = tm.render_frames(replay, tmp_path, width=64, height=48)
    assert [p.name for p in paths] == ["mujoco-opening-0.png"]
    image = np.asarray(Image.open(paths[0]))
    assert image.std() > 0  # not blank
    assert tm.LAST_RENDERER in ("mujoco", "matplotlib")


@needs_mujoco
def test_rendering_leaves_the_process_able_to_train(tmp_path) -> None:
    # Mesa's EGL loads the system LLVM; triton (imported by torch's training code) then
    # crashed the process on the clash. The renderer runs in a child process instead.
    pytest.importorskip("triton")
    code = """
import sys, tensegrity_rs as tr
from tensegrity_rs import mujoco as tm
from tensegrity_rs.course import preset_course, run_course
s = tr.six_bar()
one = run_course(s, preset_course(s), steps=4, frames_per_segment=1)
tm.render_frames(tm.replay_course(one, 1.0), sys.argv[1], [0], width=32, height=24)
import triton
print(tm.LAST_RENDERER)
"""
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                          text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() in ("mujoco", "matplotlib")


@needs_mujoco
def test_course_command_replays_in_mujoco(capsys, tmp_path) -> None:
    from tensegrity_rs.cli import main

    args = ["course", "--no-animation", "--out", str(tmp_path / "run")]
    for bad in ("0", "-2", "fast"):
        assert main([*args, "--mujoco", bad]) == 2
        assert "--mujoco: must be a speed > 0" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # refused before any work
    assert main([*args, "--mujoco", "1e-6"]) == 2  # known too slow only from the plan
    assert "speed: too slow" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # refused before any figure
    assert main([*args, "--mujoco", "0.5"]) == 0
    out = capsys.readouterr().out
    line = "MuJoCo replay of slots at 0.5 rest length/s (damping ratio 1, tension_only cables)"
    assert f"{line}: passed=True" in out
    assert (tmp_path / "run" / "slots-mujoco-opening-3.png").exists()


@needs_mujoco
def test_render_falls_back_to_matplotlib_views_of_mujoco_states(one, tmp_path, monkeypatch) -> None:
    from PIL import Image

    def no_context(*args, **kwargs):
        raise tm.NoGLContext("no OpenGL context")

    monkeypatch.setattr(tm, "_render_mujoco", no_context)
    replay = tm.replay_course(one, 1.0)
    (path,) = tm.render_frames(replay, tmp_path, name="fallback")
    assert tm.LAST_RENDERER == "matplotlib" and path.name == "fallback-opening-0.png"
    assert np.asarray(Image.open(path)).std() > 0

    # For real: a GL back end that cannot open a context here (GLFW without a display).
    code = (
        "import sys; import tensegrity_rs as tr; from tensegrity_rs import mujoco as tm\n"
        "from tensegrity_rs.course import preset_course, run_course\n"
        "s = tr.six_bar(); c = run_course(s, preset_course(s), steps=4, frames_per_segment=1)\n"
        "tm.render_frames(tm.replay_course(c, 1.0), sys.argv[1], [0], width=32, height=24)\n"
        "print(tm.LAST_RENDERER)"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    run = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                         text=True, env=dict(env, MUJOCO_GL="glfw"), timeout=300)  # fmt: skip
    assert run.returncode == 0 and run.stdout.strip() == "matplotlib", run.stderr[-500:]

    # Any other failure of the renderer is an error, not a quiet fallback.
    def broken(*args, **kwargs):
        raise RuntimeError("MuJoCo's renderer failed: a bug")

    monkeypatch.setattr(tm, "_render_mujoco", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        tm.render_frames(replay, tmp_path, name="broken")
