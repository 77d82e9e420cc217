"""Certified morphing: every certificate is re-verified independently."""

from __future__ import annotations

import numpy as np
import pytest

import tensegrity_rs as tr
from tensegrity_rs.morphing import certify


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
    out = certify(robot, broken[None], a, h, fallbacks=robot.rest_lengths[None], max_iter=0)
    assert out.source[0] == "cannot_fit"
    out = certify(robot, broken[None], a, h, fallbacks=robot.rest_lengths[None])
    assert out.fitted[0] and out.source[0] in ("fallback", "fallback_repaired")


def test_an_impossible_opening_says_cannot_fit(robot) -> None:
    a = np.array([[0.0, 1.0, 0.0]])
    out = certify(robot, robot.rest_lengths[None], a, [0.05], bounds=(0.2, 0.3))
    assert not out.fitted[0] and out.stable[0] and out.source[0] == "cannot_fit"
    assert 0.05 < out.width[0] < numpy_width(robot.nominal_positions, a[0])
    assert out.clearance[0] < 0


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
        (dict(threads=0), "threads"),
        (dict(threads=10**6), r"threads: must be an integer in \[1, 1024\]"),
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
