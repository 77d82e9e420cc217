"""Certified morphing: every certificate is re-verified independently."""

from __future__ import annotations

import numpy as np
import pytest

import tensegrity_rs as tr
from tensegrity_rs.morphing import DEFAULT_BOUNDS, certify, replay_path


def numpy_width(x: np.ndarray, a: np.ndarray) -> np.ndarray:
    s = x @ (a / np.linalg.norm(a))
    return s.max(axis=-1) - s.min(axis=-1)


def random_directions(k: int, seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).standard_normal((k, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_certificates_hold_when_re_solved(robot) -> None:
    a = random_directions(12, 0)
    h = 0.92 * np.array([numpy_width(robot.nominal_positions, d) for d in a])
    out = certify(robot, np.tile(robot.rest_lengths, (12, 1)), a, h, bounds=(0.2, 0.3))
    assert out.fitted.all() and out.stable.all()
    assert set(out.source) <= {"proposal", "repaired"}
    again = tr.solve_equilibrium(robot, out.rest_lengths)
    assert again.ok.all()
    widths = np.array([numpy_width(x, d) for x, d in zip(again.positions, a)])
    assert (widths <= h * (1 + 1e-9)).all()
    np.testing.assert_allclose(out.clearance, h - out.width)
    assert (out.rest_lengths[:, :24] >= 0.2).all() and (out.rest_lengths[:, :24] <= 0.3).all()
    np.testing.assert_array_equal(out.rest_lengths[:, 24:], 0.5)


def test_a_fitting_proposal_is_returned_unchanged(robot) -> None:
    a = np.array([[0.0, 0.0, 1.0]])
    h = [1.01 * numpy_width(robot.nominal_positions, a[0])]
    out = certify(robot, robot.rest_lengths[None], a, h)
    assert out.source[0] == "proposal" and out.iterations[0] == 0
    np.testing.assert_array_equal(out.rest_lengths[0], robot.rest_lengths)


def test_fallback_is_used_when_the_proposal_cannot_be_repaired(robot) -> None:
    a = np.array([[1.0, 0.0, 0.0]])
    h = [0.9 * numpy_width(robot.nominal_positions, a[0])]
    broken = robot.rest_lengths.copy()
    broken[:24] = 0.0  # every cable slack to zero: no stable equilibrium near the start
    # Bounds that admit 0 (the default would move the cables to 1e-3 and rescue them).
    wide = (0.0, np.inf)
    back = robot.rest_lengths[None]
    out = certify(robot, broken[None], a, h, fallbacks=back, max_iter=0, bounds=wide)
    assert out.source[0] == "cannot_fit"
    out = certify(robot, broken[None], a, h, fallbacks=back, bounds=wide)
    assert out.fitted[0] and out.source[0] in ("fallback", "fallback_repaired")


def test_an_impossible_opening_says_cannot_fit(robot) -> None:
    a = np.array([[0.0, 1.0, 0.0]])
    out = certify(robot, robot.rest_lengths[None], a, [0.05], bounds=(0.2, 0.3))
    assert not out.fitted[0] and out.stable[0] and out.source[0] == "cannot_fit"
    assert 0.05 < out.width[0] < numpy_width(robot.nominal_positions, a[0])
    assert out.clearance[0] < 0


def cable_stretch(robot, rest: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Length minus rest length of every cable (numpy, independent of the Rust check)."""
    i, j = robot.members[:24, 0], robot.members[:24, 1]
    return np.linalg.norm(x[..., i, :] - x[..., j, :], axis=-1) - rest[..., :24]


def assert_certificate(robot, out, k: int, a, h: float, bounds=DEFAULT_BOUNDS) -> None:
    """Opening k's path replays from nominal to its positions, valid on every step."""
    path = out.path[k]
    np.testing.assert_array_equal(path[0], robot.rest_lengths)
    np.testing.assert_array_equal(path[-1], out.rest_lengths[k])
    again = replay_path(robot, path, a, h, bounds=bounds)
    assert again.valid and again.fits == bool(out.fitted[k])
    assert np.abs(again.positions[-1] - out.positions[k]).max() <= 1e-9
    assert (path[:, :24] >= bounds[0]).all() and (path[:, :24] <= bounds[1]).all()
    assert (path[:, 24:] == robot.rest_lengths[24:]).all()
    assert (cable_stretch(robot, path, again.positions) >= -1e-12).all()
    assert numpy_width(again.positions[-1], a) == pytest.approx(out.width[k], abs=1e-12)


def test_repaired_certificates_replay_from_nominal_with_bounds_on_every_step(robot) -> None:
    # Before certificates were paths, some repaired rest lengths solved directly from the
    # nominal shape reached another equilibrium branch (3 of 400 random openings at 0.75 of
    # the nominal width in the nominal frame of commit 75c7905): a certificate is its path,
    # replayed from nominal, not its final rest lengths.
    a = random_directions(40, 5)
    h = 0.8 * np.array([numpy_width(robot.nominal_positions, d) for d in a])
    bounds = (0.15, 0.35)
    out = certify(robot, np.tile(robot.rest_lengths, (40, 1)), a, h, bounds=bounds)
    assert out.fitted.mean() > 0.9 and (out.source[out.fitted] == "repaired").all()
    for k in range(40):
        assert_certificate(robot, out, k, a[k], h[k], bounds)
    assert max(len(p) for p in out.path) > 3


def test_a_proposal_outside_the_bounds_is_moved_into_them(robot) -> None:
    proposal = robot.rest_lengths.copy()
    proposal[:24] = 0.26
    a = np.array([[0.0, 0.0, 1.0]])
    out = certify(robot, proposal[None], a, [1.0], bounds=(0.2, 0.25))
    assert out.fitted[0] and out.source[0] == "repaired"
    np.testing.assert_array_equal(out.rest_lengths[0, :24], 0.25)
    assert out.path[0].shape == (2, 30)
    assert_certificate(robot, out, 0, a[0], 1.0, (0.2, 0.25))


def test_a_fitting_proposal_is_one_step_from_nominal(robot) -> None:
    proposal = robot.full_rest_lengths(np.full(24, 0.26))
    out = certify(robot, proposal[None], [[0.0, 1.0, 0.0]], [1.0])
    assert out.source[0] == "proposal" and out.iterations[0] == 0
    np.testing.assert_array_equal(out.path[0], [robot.rest_lengths, proposal])


def test_a_vanishing_gap_certifies_no_pushing_cable(robot) -> None:
    a = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.3, -0.2, 0.9]])
    out = certify(robot, np.tile(robot.rest_lengths, (3, 1)), a, [1e-6] * 3)
    assert out.stable.all()
    np.testing.assert_array_equal(out.fitted, out.width <= 1e-6)
    assert (cable_stretch(robot, out.rest_lengths, out.positions) >= -1e-12).all()
    for k in range(3):
        assert_certificate(robot, out, k, a[k], 1e-6)


def test_replay_flags_every_step_that_breaks_a_rule(robot) -> None:
    nominal = robot.rest_lengths
    too_long = nominal.copy()
    too_long[5] = 0.31  # outside (0.2, 0.3)
    pushing = nominal.copy()
    pushing[3] = 0.6  # far longer than its span: the equilibrium has it pushing
    rod = nominal.copy()
    rod[26] = 0.45  # a passive member: no actuator changes it
    path = np.array([nominal, too_long, pushing, nominal, rod])
    r = replay_path(robot, path, [0.0, 0.0, 1.0], 10.0, bounds=(0.2, 0.3))
    assert r.actuatable.tolist() == [True, False, False, True, False]
    assert r.taut[:2].all() and not r.taut[2]
    assert not r.valid and not r.fits
    assert r.positions.shape == (5, 12, 3) and r.width.shape == (5,)
    np.testing.assert_allclose(r.positions[0], robot.nominal_positions, atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(path=np.ones((2, 29))), "path"),
        (dict(path=np.ones((0, 30))), "path"),
        (dict(path=np.full((1, 30), -0.1)), "path"),
        (dict(direction=[0.0, 0.0, 0.0]), "direction"),
        (dict(direction=[0.0, 1.0]), "direction"),
        (dict(width=0.0), "width"),
        (dict(width=np.nan), "width"),
        (dict(bounds=(0.3, 0.2)), "bounds"),
        (dict(bounds=(0.26, 0.4)), r"bounds: \(0.26, 0.4\) excludes member 0's nominal"),
    ],
)
def test_replay_bad_input(robot, kwargs, message) -> None:
    args = dict(path=robot.rest_lengths[None], direction=[0.0, 0.0, 1.0], width=0.5)
    args.update(kwargs)
    with pytest.raises(tr.TensegrityInputError, match=message):
        replay_path(robot, **args)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(directions=[[0.0, 0.0, 0.0]]), "directions"),
        (dict(directions=[[np.nan, 0.0, 1.0]]), "directions"),
        (dict(widths=[0.0]), "widths"),
        (dict(widths=[np.nan]), "widths"),
        (dict(widths=[0.3, 0.3]), "widths"),
        (dict(proposals=np.ones((1, 29))), "proposals"),
        (dict(margin=1.5), "margin"),
        (dict(bounds=(0.3, 0.2)), "bounds"),
        (dict(bounds=(0.26, 0.4)), "bounds: .* excludes member 0's nominal rest length"),
        (dict(threads=0), "threads"),
        (dict(threads=10**6), r"threads: must be between 1 and 1024, got 1000000"),
        (dict(threads=1.5), "threads"),
        (dict(max_iter=-1), "max_iter"),
        (dict(max_iter=True), "max_iter"),
        (dict(proposals=np.ones((1, 30)) * (0.25 + 0j)), "proposals.*complex"),
    ],
)
def test_bad_input(robot, kwargs, message) -> None:
    args = dict(proposals=robot.rest_lengths[None], directions=[[0.0, 0.0, 1.0]], widths=[0.4])
    args.update(kwargs)
    with pytest.raises(tr.TensegrityInputError, match=message):
        certify(robot, **args)


def test_pool_fallbacks_certify_every_opening_the_pool_can_fit(robot) -> None:
    from tensegrity_rs.morphing import pool_proposer

    pool = tr.generate_pool(robot, 400, seed=3, progress=False)
    labels = tr.label_openings(pool, 120, seed=4, progress=False)
    fitted = labels.frame["fitted"].to_numpy()
    a, h = labels.directions[fitted], labels.widths[fitted]
    fallbacks = pool_proposer(pool)(a, h)
    out = certify(robot, np.tile(robot.rest_lengths, (len(h), 1)), a, h, fallbacks=fallbacks)
    assert out.fitted.all()
    again = tr.solve_equilibrium(robot, out.rest_lengths)
    widths = np.array([numpy_width(x, d) for x, d in zip(again.positions, a)])
    assert (widths <= h * (1 + 1e-9)).all()
