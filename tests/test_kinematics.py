"""Sensitivities against finite differences; inverse kinematics reaches known targets."""

from __future__ import annotations

import numpy as np
import pytest

import tensegrity_rs as tr


def test_jacobian_matches_finite_differences_of_fk(robot, random_rest) -> None:
    rest = random_rest[3]
    x = tr.solve_equilibrium(robot, rest, tol=1e-12).positions
    jac = tr.equilibrium_jacobian(robot, rest, x)
    eps = 1e-6
    for member in [0, 9, 23]:
        up, down = rest.copy(), rest.copy()
        up[member] += eps
        down[member] -= eps
        fd = (
            tr.solve_equilibrium(robot, up, tol=1e-12).positions
            - tr.solve_equilibrium(robot, down, tol=1e-12).positions
        ) / (2 * eps)
        np.testing.assert_allclose(jac[:, :, member], fd, atol=1e-6)


def test_jacobian_keeps_the_centroid(robot, random_rest) -> None:
    rest = random_rest[0]
    x = tr.solve_equilibrium(robot, rest).positions
    jac = tr.equilibrium_jacobian(robot, rest, x, members=[24, 25])
    np.testing.assert_allclose(jac.sum(axis=0), 0.0, atol=1e-10)


def test_ik_reaches_targets_made_from_known_rest_lengths(robot, random_rest) -> None:
    c = robot.output_matrix([0, 5, 9], axes=[0, 1, 2])
    for rest in random_rest[:3]:
        x = tr.solve_equilibrium(robot, rest).positions
        target = c @ x.reshape(-1)
        result = tr.inverse_kinematics(robot, target, c)
        assert result.converged and result.stable
        assert result.residual <= 1e-8
        again = tr.solve_equilibrium(robot, result.rest_lengths, result.positions)
        np.testing.assert_allclose(c @ again.positions.reshape(-1), target, atol=1e-7)
        np.testing.assert_array_equal(result.rest_lengths[24:], 0.5)  # N rho held


def test_ik_unreachable_target_returns_closest_stable_result(robot) -> None:
    c = robot.output_matrix([0], axes=[0, 1, 2])
    target = np.array([3.0, 3.0, 3.0])
    start = np.linalg.norm(target - c @ robot.nominal_positions.reshape(-1))
    result = tr.inverse_kinematics(robot, target, c, max_iter=20)
    assert not result.converged and result.stable
    assert 0 < result.residual < start
    assert result.residual == pytest.approx(np.linalg.norm(target - result.output))


def test_ik_bad_input(robot) -> None:
    c = robot.output_matrix([0], axes=[2])
    with pytest.raises(tr.TensegrityInputError, match="output_matrix"):
        tr.inverse_kinematics(robot, [0.1, 0.2], c)
    with pytest.raises(tr.TensegrityInputError, match="target"):
        tr.inverse_kinematics(robot, [np.nan], c)
    with pytest.raises(tr.TensegrityInputError, match="initial_rest_lengths"):
        tr.inverse_kinematics(robot, [0.1], c, np.full(30, -1.0))
    with pytest.raises(tr.TensegrityInputError, match="members"):
        tr.equilibrium_jacobian(robot, robot.rest_lengths, robot.nominal_positions, [30])
    with pytest.raises(tr.TensegrityInputError, match="positions: is not an equilibrium"):
        tr.equilibrium_jacobian(robot, robot.rest_lengths * 0 + 1.0, robot.nominal_positions * 0.01)
    with pytest.raises(tr.TensegrityInputError, match="members: must be integers"):
        tr.equilibrium_jacobian(robot, robot.rest_lengths, robot.nominal_positions, [1.7])
    with pytest.raises(tr.TensegrityInputError, match="max_iter"):
        tr.inverse_kinematics(robot, [0.1], c, max_iter=-1)
    with pytest.raises(tr.TensegrityInputError, match="target.*complex"):
        tr.inverse_kinematics(robot, [0.1 + 1j], c)
    # The real rule: used to be raw float() errors (or True taken as 1.0).
    for kwargs in (dict(tol="x"), dict(tol=True), dict(min_rest_length=None),
                   dict(min_rest_length=[0.01]), dict(min_rest_length=0.01j)):  # fmt: skip
        (name,) = kwargs
        with pytest.raises(tr.TensegrityInputError, match=f"{name}: must be a real number"):
            tr.inverse_kinematics(robot, [0.1], c, **kwargs)
    with pytest.raises(tr.TensegrityInputError, match="structure: must be a tensegrity_rs"):
        tr.inverse_kinematics(None, [0.1], c)
    with pytest.raises(tr.TensegrityInputError, match="structure: must be a tensegrity_rs"):
        tr.equilibrium_jacobian(5, robot.rest_lengths, robot.nominal_positions)


def test_jacobian_refuses_positions_that_are_not_an_equilibrium(robot, random_rest) -> None:
    # Issue 10: it used to return numbers for any positions. Now the largest net node
    # force may be at most max(1e-6 x the largest member force, 1e-9).
    rest = random_rest[1]
    x = tr.solve_equilibrium(robot, rest).positions
    assert tr.equilibrium_jacobian(robot, rest, x).shape == (12, 3, 24)
    nudged = x + 1e-4 * np.random.default_rng(0).standard_normal(x.shape)
    with pytest.raises(tr.TensegrityInputError, match="positions: is not an equilibrium"):
        tr.equilibrium_jacobian(robot, rest, nudged)
    with pytest.raises(tr.TensegrityInputError, match="positions: is not an equilibrium"):
        tr.equilibrium_jacobian(robot, random_rest[2], x)  # another sample's rest lengths


def test_jacobian_of_an_unstable_equilibrium_is_refused() -> None:
    # prism(100) prestrains its verticals by 0.3%; 5% longer, it relaxes to a stress-free
    # mechanism: an equilibrium (the 1e-9 floor accepts it, its member forces being ~0)
    # that is not stable.
    s = tr.prism(100)
    rest = s.rest_lengths.copy()
    rest[s.actuated_indices] *= 1.05
    eq = tr.solve_equilibrium(s, rest)
    assert eq.converged and not eq.stable
    with pytest.raises(tr.TensegrityInputError, match="not a stable equilibrium"):
        tr.equilibrium_jacobian(s, rest, eq.positions)
