"""Forward kinematics: physics invariants, agreement with numpy, batching, bad input."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

import tensegrity_rs as tr
from conftest import kabsch_align, numpy_energy, numpy_forces


def perturbed(robot: tr.Structure, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = robot.nominal_positions + 0.02 * rng.standard_normal((12, 3))
    rest = robot.full_rest_lengths(rng.uniform(0.2, 0.3, 24))
    return x, rest


def test_energy_and_forces_agree_with_numpy(robot: tr.Structure) -> None:
    x, rest = perturbed(robot)
    assert tr.energy(robot, x, rest) == pytest.approx(numpy_energy(robot, x, rest), rel=1e-13)
    np.testing.assert_allclose(tr.forces(robot, x, rest), numpy_forces(robot, x, rest), atol=1e-11)


def test_forces_are_minus_the_energy_gradient(robot: tr.Structure) -> None:
    x, rest = perturbed(robot, 1)
    eps = 1e-6
    grad = np.zeros(36)
    for k in range(36):
        step = np.zeros(36)
        step[k] = eps
        up = numpy_energy(robot, x + step.reshape(12, 3), rest)
        down = numpy_energy(robot, x - step.reshape(12, 3), rest)
        grad[k] = (up - down) / (2 * eps)
    np.testing.assert_allclose(-tr.forces(robot, x, rest).reshape(-1), grad, atol=1e-6)


def test_hessian_is_symmetric_and_matches_force_differences(robot: tr.Structure) -> None:
    x, rest = perturbed(robot, 2)
    h = tr.stiffness_matrix(robot, x, rest)
    np.testing.assert_array_equal(h, h.T)
    eps = 1e-6
    for k in range(36):
        step = np.zeros(36)
        step[k] = eps
        up = tr.forces(robot, x + step.reshape(12, 3), rest).reshape(-1)
        down = tr.forces(robot, x - step.reshape(12, 3), rest).reshape(-1)
        np.testing.assert_allclose(-(up - down) / (2 * eps), h[:, k], atol=1e-5)


def test_hessian_has_six_rigid_zero_modes_at_the_nominal_state(robot: tr.Structure) -> None:
    h = tr.stiffness_matrix(robot, robot.nominal_positions, robot.rest_lengths)
    eig = np.linalg.eigvalsh(h)
    assert np.abs(eig[:6]).max() < 1e-8 * eig[-1]
    assert eig[6] > 1e-6 * eig[-1], "the nominal equilibrium must be stable"


def test_converged_solutions_have_zero_residual(robot, random_rest) -> None:
    eq = tr.solve_equilibrium(robot, random_rest)
    assert eq.converged.all() and eq.stable.all()
    assert (eq.residual <= 1e-9).all()
    for x, rest, e in zip(eq.positions, random_rest, eq.energy):
        assert np.abs(numpy_forces(robot, x, rest)).max() < 1e-8
        assert e == pytest.approx(numpy_energy(robot, x, rest), rel=1e-12)


def test_stable_solutions_are_local_energy_minima(robot, random_rest) -> None:
    eq = tr.solve_equilibrium(robot, random_rest[:8])
    for x, rest in zip(eq.positions, random_rest[:8]):
        eig = np.linalg.eigvalsh(tr.stiffness_matrix(robot, x, rest))
        assert eig[6] > 0 and np.abs(eig[:6]).max() < 1e-6 * eig[-1]


def test_agrees_with_an_independent_scipy_minimisation(robot, random_rest) -> None:
    for rest in random_rest[:4]:
        result = minimize(
            lambda v, rest=rest: numpy_energy(robot, v.reshape(12, 3), rest),
            robot.nominal_positions.reshape(-1),
            jac=lambda v, rest=rest: -numpy_forces(robot, v.reshape(12, 3), rest).reshape(-1),
            method="BFGS",
            options={"gtol": 1e-10, "maxiter": 5000},
        )
        ours = tr.solve_equilibrium(robot, rest).positions
        theirs = kabsch_align(result.x.reshape(12, 3), robot.nominal_positions)
        np.testing.assert_allclose(ours, theirs, atol=1e-6)


def test_nominal_rest_lengths_reproduce_the_nominal_shape(robot: tr.Structure) -> None:
    eq = tr.solve_equilibrium(robot, robot.rest_lengths)
    np.testing.assert_allclose(eq.positions, robot.nominal_positions, atol=1e-12)


def test_body_frame_is_centred_and_aligned_with_numpy_kabsch(robot, random_rest) -> None:
    raw = tr.solve_equilibrium(robot, random_rest[:8], frame="solver").positions
    body = tr.solve_equilibrium(robot, random_rest[:8]).positions
    for r, b in zip(raw, body):
        np.testing.assert_allclose(b.mean(axis=0), 0.0, atol=1e-12)
        np.testing.assert_allclose(b, kabsch_align(r, robot.nominal_positions), atol=1e-10)


def test_rigidly_moved_initial_guesses_give_the_same_shape(robot, random_rest) -> None:
    rest = random_rest[:6]
    reference = tr.solve_equilibrium(robot, rest).positions
    rot = Rotation.from_euler("xyz", [0.7, -0.4, 2.1]).as_matrix()
    moved = robot.nominal_positions @ rot.T + np.array([3.0, -1.0, 0.5])
    again = tr.solve_equilibrium(robot, rest, moved)
    assert again.converged.all()
    np.testing.assert_allclose(again.positions, reference, atol=1e-8)
    # In the solver frame the answer carries the rigid motion of the start.
    raw = tr.solve_equilibrium(robot, rest, moved, frame="solver").positions
    assert np.abs(raw.mean(axis=1) - [3.0, -1.0, 0.5]).max() < 0.05


def test_batch_equals_single_solves(robot, random_rest) -> None:
    batch = tr.solve_equilibrium(robot, random_rest[:10])
    for b, rest in enumerate(random_rest[:10]):
        one = tr.solve_equilibrium(robot, rest)
        np.testing.assert_array_equal(one.positions, batch.positions[b])
        assert one.iterations == batch.iterations[b]
    assert batch.positions.shape == (10, 12, 3) and batch.converged.shape == (10,)


@pytest.mark.parametrize("method", ["lockstep", "reference"])
def test_thread_count_does_not_change_a_bit(robot, random_rest, method) -> None:
    one = tr.solve_equilibrium(robot, random_rest, threads=1, method=method)
    two = tr.solve_equilibrium(robot, random_rest, threads=2, method=method)
    three = tr.solve_equilibrium(robot, random_rest, threads=3, method=method)
    for other in (two, three):
        np.testing.assert_array_equal(one.positions, other.positions)
        np.testing.assert_array_equal(one.residual, other.residual)
        np.testing.assert_array_equal(one.iterations, other.iterations)


@pytest.mark.parametrize("spread", [0.05, 0.1])
def test_lockstep_gives_the_reference_answers(robot, spread) -> None:
    """The default (lock-step) and the reference solver: same shapes to 1e-10, same flags."""
    assert tr._core.default_settings()["solver"]["method"] == "lockstep"
    rng = np.random.default_rng(11)
    rest = robot.full_rest_lengths(rng.uniform(0.25 - spread, 0.25 + spread, (300, 24)))
    new = tr.solve_equilibrium(robot, rest)
    old = tr.solve_equilibrium(robot, rest, method="reference")
    np.testing.assert_array_equal(new.converged, old.converged)
    np.testing.assert_array_equal(new.stable, old.stable)
    assert np.abs(new.positions - old.positions).max() <= 1e-10
    assert new.ok.all()
    for p in (3, 10, 40):
        s = tr.prism(p)
        u = np.asarray(s.rest_lengths)[s.actuated_indices]
        # Shortened verticals: a stable prestressed shape. Lengthened: for p = 40 a
        # stress-free mechanism (unstable), whose equilibria form a continuum: positions
        # are not determined there beyond round-off, so only the flags are compared.
        rest = s.full_rest_lengths(np.stack([0.98 * u, 1.05 * u]))
        new, old = (tr.solve_equilibrium(s, rest, method=m) for m in ("lockstep", "reference"))
        np.testing.assert_array_equal(new.converged, old.converged)
        np.testing.assert_array_equal(new.stable, old.stable)
        assert new.stable[0] and not (p == 40 and new.stable[1])
        gap = np.abs(new.positions - old.positions).max(axis=(1, 2))
        assert (gap[new.stable] <= 1e-10).all(), (p, gap)


def test_per_sample_initial_guesses(robot, random_rest) -> None:
    first = tr.solve_equilibrium(robot, random_rest[:5])
    warm = tr.solve_equilibrium(robot, random_rest[:5], first.positions)
    assert (warm.iterations <= 1).all()
    np.testing.assert_allclose(warm.positions, first.positions, atol=1e-9)


def test_non_convergence_is_a_flag_not_an_exception(robot, random_rest) -> None:
    eq = tr.solve_equilibrium(robot, random_rest[:4], max_iter=1)
    assert not eq.converged.any()
    assert (eq.status == "max_iterations").all()
    assert (eq.iterations == 1).all()


def test_large_deformation_pools_flag_only_genuine_failures(robot) -> None:
    """A sample flagged unconverged must not converge when restarted where it stopped.

    With the gauge chosen once from the nominal start, 32 of these 400 samples stalled at
    max_iter with forces of order one on the pinned coordinates (every one converged on
    restart): the solver, not the physics, biased pools against large deformations.
    """
    pool = tr.generate_pool(robot, 400, spread=0.249, seed=0, progress=False)
    converged = pool.frame["converged"].to_numpy()
    rest, positions = pool.rest_lengths, pool.positions
    failed = np.flatnonzero(~converged)
    if failed.size:
        again = tr.solve_equilibrium(robot, rest[failed], positions[failed])
        assert not again.converged.any(), f"samples {failed[again.converged]} stalled"
    assert converged.mean() >= 0.99
    # Converged means every node in balance, checked independently of the solver.
    worst = max(np.abs(numpy_forces(robot, x, r)).max() for x, r in zip(positions, rest))
    assert worst < 1e-9 * 1.01


def test_larger_structures_solve(robot) -> None:
    s = tr.prism(40)
    rest = s.full_rest_lengths(s.rest_lengths[s.actuated_indices] * 1.01)
    eq = tr.solve_equilibrium(s, rest)
    assert eq.converged and eq.stable
    assert np.abs(numpy_forces(s, eq.positions, rest)).max() < 1e-8


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(rest_lengths=np.full(29, 0.25)), "rest_lengths"),
        (dict(rest_lengths=np.full((2, 3, 30), 0.25)), "rest_lengths"),
        (dict(rest_lengths=np.r_[np.nan, np.full(29, 0.25)]), "rest_lengths.*finite"),
        (dict(rest_lengths=np.r_[np.inf, np.full(29, 0.25)]), "rest_lengths.*finite"),
        (dict(rest_lengths=np.r_[-0.1, np.full(29, 0.25)]), "rest_lengths.*negative"),
        (dict(initial=np.zeros((11, 3))), "initial"),
        (dict(initial=np.full((12, 3), np.nan)), "initial.*finite"),
        (dict(initial=np.zeros((12, 3))), "initial.*zero length"),
        (dict(initial=np.ones((3, 12, 3)) * np.arange(36).reshape(12, 3)), "initial.*3 config"),
        (dict(threads=0), "threads"),
        (dict(method="fast"), r"method: must be one of lockstep, reference"),
        (dict(tol=-1.0), "tol"),
        (dict(tol=np.nan), "tol"),
        (dict(max_iter=0), "max_iter"),
        (dict(frame="world"), "frame"),
        # The integer rule (tensegrity_rs/_checks.py): ints and numpy ints in range only.
        (dict(threads=10**6), r"threads: must be between 1 and 1024, got 1000000"),
        (dict(threads=-1), r"threads: must be an integer .* got -1"),
        (dict(threads=1.5), "threads: .* got 1.5"),
        (dict(threads=2.0), "threads: .* got 2.0"),
        (dict(threads=True), "threads: .* got True"),
        (dict(max_iter=-1), r"max_iter: must be"),
        (dict(max_iter=2**64), r"max_iter: must be"),
        (dict(max_iter=np.float64(10)), "max_iter"),
        (dict(dense_max_nodes=-1), "dense_max_nodes"),
        (dict(rest_lengths=np.tile(np.full(30, 0.25 + 1e-3j), (2, 1))), "rest_lengths.*complex"),
        (dict(initial=np.zeros((12, 3), complex)), "initial.*complex"),
        (dict(rest_lengths=[[0.25] * 30, [0.25] * 29]), "rest_lengths"),
        # The real rule (_checks.real): used to be raw float() errors, or True taken as 1.0.
        (dict(tol="x"), "tol: must be a real number, got 'x'"),
        (dict(tol=None), "tol: must be a real number, got None"),
        (dict(tol=True), "tol: must be a real number, got True"),
        (dict(tol=np.bool_(True)), "tol: must be a real number"),
        (dict(tol=1e-9 + 0j), "tol: must be a real number"),
        (dict(tol=[1e-9]), "tol: must be a real number"),
        (dict(tol=10**400), "tol: must be a real number"),
    ],
)
def test_bad_input_raises_clear_errors(robot, kwargs, message) -> None:
    args = dict(rest_lengths=np.tile(robot.rest_lengths, (2, 1)))
    args.update(kwargs)
    with pytest.raises(tr.TensegrityInputError, match=message):
        tr.solve_equilibrium(robot, **args)


def test_numpy_integers_are_accepted_and_huge_thread_counts_clamped(robot, random_rest) -> None:
    rest = random_rest[:8]
    want = tr.solve_equilibrium(robot, rest)
    got = tr.solve_equilibrium(
        robot, rest, max_iter=np.uint8(100), threads=np.int64(2), dense_max_nodes=np.int32(100)
    )
    np.testing.assert_array_equal(got.positions, want.positions)
    # The most threads allowed, on a batch of 8: 8 workers, the same bytes.
    most = tr.solve_equilibrium(robot, rest, threads=tr._core.MAX_THREADS)
    np.testing.assert_array_equal(most.positions, want.positions)


CTRL_C = {
    "long solve": "s.rest_lengths * 1.01, tol=1e-300, max_iter=2**32 - 1",
    "huge batch": "np.tile(s.rest_lengths * 1.01, (20_000, 1)), tol=1e-300, max_iter=1000",
}


@pytest.mark.skipif(not hasattr(signal, "SIGINT") or sys.platform == "win32", reason="SIGINT")
@pytest.mark.parametrize("call", CTRL_C.values(), ids=CTRL_C.keys())
def test_ctrl_c_interrupts_a_long_solve(call) -> None:
    # tol=1e-300 is never reached: without Ctrl-C each solve runs to max_iter.
    script = (
        "import sys, numpy as np, tensegrity_rs as tr\n"
        "s = tr.six_bar()\n"
        "print('solving', flush=True)\n"
        f"tr.solve_equilibrium(s, {call}, threads=2)\n"
    )
    child = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline() == "solving\n"
        time.sleep(1.0)
        sent = time.monotonic()
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=30)
    finally:
        child.kill()
    assert time.monotonic() - sent < 10, "took too long to stop"
    assert child.returncode != 0 and err.rstrip().endswith("KeyboardInterrupt"), err
    assert "solve_equilibrium" in err


@pytest.mark.parametrize("fn", [tr.energy, tr.forces, tr.stiffness_matrix])
def test_single_sample_functions_validate(robot, fn) -> None:
    with pytest.raises(tr.TensegrityInputError, match="positions"):
        fn(robot, np.zeros((11, 3)), robot.rest_lengths)
    with pytest.raises(tr.TensegrityInputError, match="rest_lengths"):
        fn(robot, robot.nominal_positions, robot.rest_lengths[:5])
    with pytest.raises(tr.TensegrityInputError, match="positions.*zero length"):
        fn(robot, np.zeros((12, 3)), robot.rest_lengths)


def test_public_defaults_are_the_rust_defaults() -> None:
    """Each default is written once, in Rust: the Python signatures read it."""
    import inspect

    from tensegrity_rs.morphing import DEFAULT_BOUNDS, certify

    rust = tr._core.default_settings()
    checks = [
        (
            tr.solve_equilibrium,
            "solver",
            ["tol", "max_iter", "frame", "dense_max_nodes", "method"],
        ),
        (tr.generate_pool, "solver", ["tol", "max_iter"]),
        (tr.inverse_kinematics, "ik", ["tol", "max_iter", "min_rest_length"]),
        (certify, "morph", ["margin", "max_iter"]),
    ]
    for function, group, names in checks:
        params = inspect.signature(function).parameters
        for name in names:
            assert params[name].default == rust[group][name], (function.__name__, name)
    assert DEFAULT_BOUNDS == rust["morph"]["bounds"]
    assert rust["solver"]["tol"] == 1e-9 and rust["morph"]["bounds"][0] == 1e-3


def test_real_and_structure_arguments(robot, random_rest) -> None:
    rest = random_rest[:2]
    want = tr.solve_equilibrium(robot, rest, tol=1e-10)
    for tol in (np.float32(1e-10), np.float64(1e-10), np.array(1e-10)):
        got = tr.solve_equilibrium(robot, rest, tol=tol)
        np.testing.assert_array_equal(got.positions, want.positions)
    tr.solve_equilibrium(robot, rest, tol=1)  # a Python int is a real number
    # Used to be AttributeError: 'NoneType' object has no attribute 'num_members'.
    for call in (
        lambda: tr.solve_equilibrium(None, rest),
        lambda: tr.energy(5, robot.nominal_positions, robot.rest_lengths),
        lambda: tr.forces("six-bar", robot.nominal_positions, robot.rest_lengths),
        lambda: tr.stiffness_matrix(5, robot.nominal_positions, robot.rest_lengths),
    ):
        with pytest.raises(tr.TensegrityInputError, match="structure: must be a tensegrity_rs"):
            call()
