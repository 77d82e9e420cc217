"""Openings and fitting checked against independent numpy / scipy computations."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

import tensegrity_rs as tr
from tensegrity_rs import TensegrityInputError


def np_width(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Width of (..., n, 3) along unit-normalised (D, 3): shape (..., D)."""
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    p = np.einsum("...nk,dk->...nd", x, d)
    return p.max(axis=-2) - p.min(axis=-2)


def sphere(count: int) -> np.ndarray:
    """Fibonacci points on the upper hemisphere (widths are even in the direction)."""
    i = np.arange(count) + 0.5
    z = 1.0 - i / count
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


@pytest.fixture(scope="module")
def six_bar() -> tr.Structure:
    return tr.six_bar()


@pytest.fixture(scope="module")
def pool(six_bar: tr.Structure) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """60 real six-bar equilibria, cables uniform in 0.25 +/- 0.05."""
    rng = np.random.default_rng(0)
    rest = six_bar.full_rest_lengths(rng.uniform(0.2, 0.3, (60, 24)))
    eq = tr.solve_equilibrium(six_bar, rest)
    return rest, eq.positions, eq.ok


# Width -------------------------------------------------------------------------------------


def test_width_matches_numpy_with_broadcast_shapes() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 7, 3))
    d = rng.normal(size=(5, 3))
    got = tr.width(x, d, threads=2)
    assert got.shape == (4, 5)
    np.testing.assert_allclose(got, np_width(x, d), rtol=1e-13, atol=1e-14)
    assert tr.width(x[0], d).shape == (5,)
    assert tr.width(x, d[0]).shape == (4,)
    single = tr.width(x[0], d[0])
    assert isinstance(single, float)
    assert single == pytest.approx(np_width(x[0], d[:1])[0], rel=1e-13)
    # Scaling the direction does not change the width; translating the points neither.
    assert tr.width(x[0] + [3.0, -2.0, 1.0], 7.5 * d[0]) == pytest.approx(single, rel=1e-12)


def test_paired_width_is_the_diagonal_of_all_pairs() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(6, 7, 3))
    d = rng.normal(size=(6, 3))
    got = tr.width(x, d, paired=True, threads=2)
    assert got.shape == (6,)
    np.testing.assert_allclose(got, np.diag(np_width(x, d)), rtol=1e-13, atol=1e-14)
    with pytest.raises(tr.TensegrityInputError, match="one direction per configuration"):
        tr.width(x, d[:5], paired=True)
    with pytest.raises(tr.TensegrityInputError, match="zero vector"):
        tr.width(x, np.zeros((6, 3)), paired=True)


def test_width_is_rotation_covariant() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(9, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    d = rng.normal(size=(6, 3))
    np.testing.assert_allclose(tr.width(x @ q.T, d @ q.T), tr.width(x, d), rtol=1e-12)


def test_fits_compares_width_with_the_gap(six_bar: tr.Structure) -> None:
    x = six_bar.nominal_positions
    w = tr.width(x, [0, 1, 0])
    assert tr.fits(x, [0, 1, 0], w)
    assert not tr.fits(x, [0, 1, 0], 0.999 * w)
    got = tr.fits(np.stack([x, 1.1 * x]), [0, 1, 0], 1.05 * w)
    assert got.tolist() == [True, False]
    # One configuration, one direction, one gap: a bool (was a (1,) array).
    assert tr.fits(x, [0, 1, 0], w) is True and tr.fits(x, [0, 1, 0], np.array(w)) is True
    assert tr.fits(x, np.eye(3), [w, w, w]).shape == (3,)
    # h that does not broadcast against the widths: was numpy's raw ValueError.
    pair = np.stack([x, x])
    with pytest.raises(TensegrityInputError, match=r"^h: shape \(3,\) .* shape \(2,\)"):
        tr.fits(pair, [0, 1, 0], [0.5, 0.5, 0.5])
    with pytest.raises(TensegrityInputError, match=r"^h: shape \(4,\) .* shape \(2, 3\)"):
        tr.fits(pair, np.eye(3), np.full(4, 0.5))


# SVD and exact openings --------------------------------------------------------------------


def test_svd_opening_matches_numpy_svd() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(6, 10, 3)) * [1.0, 0.7, 0.3]
    dirs, widths = tr.svd_opening(x, threads=2)
    for xb, a, w in zip(x, dirs, widths, strict=True):
        v = np.linalg.svd(xb - xb.mean(axis=0))[2][-1]
        assert abs(abs(v @ a) - 1.0) < 1e-10
        assert np.linalg.norm(a) == pytest.approx(1.0)
        assert a[np.flatnonzero(np.abs(a) > 1e-12)[0]] > 0  # canonical sign
        assert w == pytest.approx(np_width(xb, a[None])[0], rel=1e-12)
    a, w = tr.svd_opening(x[0])
    assert a.shape == (3,) and isinstance(w, float)


def test_exact_minimum_width_against_dense_sampling(six_bar: tr.Structure) -> None:
    rng = np.random.default_rng(4)
    dirs = sphere(40_000)
    sets = [rng.normal(size=(n, 3)) * [1.0, 0.5, 0.2] for n in (4, 8, 12, 25)]
    sets += [six_bar.nominal_positions, tr.prism(5).nominal_positions]
    for x in sets:
        a, exact = tr.min_width_opening(x)
        sampled = np_width(x, dirs).min()
        assert exact <= sampled + 1e-14
        # Width is Lipschitz with the diameter as constant, and every direction lies within
        # about one sample spacing of a sample.
        diameter = np.linalg.norm(x[:, None] - x[None], axis=-1).max()
        assert sampled - exact < np.sqrt(2 * np.pi / len(dirs)) * diameter
        assert np_width(x, a[None])[0] == pytest.approx(exact, rel=1e-12)
        assert exact <= tr.svd_opening(x)[1] + 1e-14
    a, w = tr.min_width_opening(six_bar.nominal_positions)
    assert w == pytest.approx(0.4226, abs=1e-4)
    assert np_width(six_bar.nominal_positions, dirs).max() == pytest.approx(0.55, abs=0.01)


def test_exact_minimum_of_a_cube_and_batches() -> None:
    cube = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    q, _ = np.linalg.qr(np.random.default_rng(5).normal(size=(3, 3)))
    dirs, widths = tr.min_width_opening(np.stack([cube, cube @ q.T, 2.0 * cube]))
    np.testing.assert_allclose(widths, [1.0, 1.0, 2.0], rtol=1e-12)
    assert dirs.shape == (3, 3)


# Direct fitting ----------------------------------------------------------------------------


def np_best_fit(
    costs: np.ndarray, x: np.ndarray, usable: np.ndarray, d: np.ndarray, h: np.ndarray
) -> np.ndarray:
    w = np_width(x, d)  # (N, K)
    ok = (w <= h) & usable[:, None]
    masked = np.where(ok, costs[:, None], np.inf)
    index = np.argmin(masked, axis=0)  # first minimum: ties go to the lower index
    return np.where(ok.any(axis=0), index, -1)


@pytest.mark.parametrize("criterion", ["rest_lengths", "shape"])
def test_best_fit_matches_numpy_brute_force(
    six_bar: tr.Structure, pool: tuple, criterion: str
) -> None:
    rest, x, ok = pool
    assert ok.sum() > 50
    nominal = six_bar.rest_lengths
    if criterion == "rest_lengths":
        costs = np.linalg.norm((rest - nominal)[:, six_bar.actuated_indices], axis=1)
    else:
        costs = np.linalg.norm((x - six_bar.nominal_positions).reshape(len(x), -1), axis=1)
    np.testing.assert_allclose(tr.criterion_costs(six_bar, rest, x, criterion), costs)
    rng = np.random.default_rng(6)
    d = rng.normal(size=(1000, 3))
    narrow = np_width(x[ok], d).min(axis=0)
    h = narrow * rng.uniform(0.97, 1.1, 1000)
    usable = ok.copy()
    usable[::7] = False
    for clearance in (0.0, 0.02):
        fit = tr.best_fit(
            six_bar, rest, x, d, h, criterion=criterion, usable=usable, clearance=clearance
        )
        want = np_best_fit(costs, x, usable, d, (1 - clearance) * h)
        np.testing.assert_array_equal(fit.index, want)
        assert 0 < fit.num_unfitted < 1000
        assert fit.num_unfitted == int((want < 0).sum())
        np.testing.assert_array_equal(fit.fitted, want >= 0)
        hit = fit.fitted
        np.testing.assert_allclose(
            fit.width[hit], np_width(x[want[hit]], d[hit]).diagonal(), rtol=1e-12
        )
        assert np.isnan(fit.width[~hit]).all()
        assert (fit.width[hit] <= (1 - clearance) * h[hit]).all()
    one = tr.best_fit(six_bar, rest, x, d, h, usable=usable, threads=1)
    np.testing.assert_array_equal(
        one.index, tr.best_fit(six_bar, rest, x, d, h, usable=usable, threads=3).index
    )


def test_narrowest_along_matches_numpy(pool: tuple) -> None:
    _, x, ok = pool
    d = np.random.default_rng(7).normal(size=(1000, 3))
    got = tr.narrowest_along(x, d, ok, threads=2)
    np.testing.assert_allclose(got, np_width(x[ok], d).min(axis=0), rtol=1e-14)
    assert isinstance(tr.narrowest_along(x, d[0]), float)
    # The narrowest along a direction can never beat the exact minimum width of the pool.
    assert got.min() >= tr.min_width_opening(x[ok])[1].min() - 1e-14


# Polytope fitting --------------------------------------------------------------------------


def test_fit_polytope_matches_scipy() -> None:
    rng = np.random.default_rng(8)
    for trial in range(8):
        a = rng.normal(size=(7, 3))
        b = rng.uniform(0.6, 1.2, 7) * np.linalg.norm(a, axis=1)
        x = rng.uniform(-0.3, 0.3, (10, 3)) + rng.normal(scale=1.5, size=3)
        if trial == 7:
            x = x * 8.0  # too big for the polytope
        c = b - (x @ a.T).max(axis=0)
        lp = scipy.optimize.linprog(
            np.zeros(3), A_ub=a, b_ub=c, bounds=[(None, None)] * 3, method="highs"
        )
        fit = tr.fit_polytope(x, a, b)
        assert fit.fits == (lp.status == 0)
        if not fit.fits:
            assert fit.translation is None and np.isnan(fit.max_constraint)
            continue
        qp = scipy.optimize.minimize(
            lambda t: t @ t,
            np.zeros(3),
            jac=lambda t: 2 * t,
            method="SLSQP",
            constraints=[scipy.optimize.LinearConstraint(a, ub=c)],
            options={"ftol": 1e-14, "maxiter": 500},
        )
        assert qp.success
        np.testing.assert_allclose(fit.translation, qp.x, atol=1e-6)
        assert np.linalg.norm(fit.translation) <= np.linalg.norm(qp.x) + 1e-9
        assert fit.max_constraint <= 1e-12
        assert fit.max_constraint == pytest.approx(((x + fit.translation) @ a.T - b).max())


def test_fit_polytope_inside_a_slab_opening(six_bar: tr.Structure) -> None:
    # The opening {-h/2 <= z <= h/2} as a polytope: fits iff the width along z <= h.
    x = six_bar.nominal_positions + [0.0, 0.0, 1.0]
    w = tr.width(x, [0, 0, 1])
    a = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    fit = tr.fit_polytope(x, a, [w / 2, w / 2])
    assert fit.fits and fit.translation[:2].tolist() == [0.0, 0.0]
    assert fit.translation[2] == pytest.approx(-(x[:, 2].max() + x[:, 2].min()) / 2)
    assert not tr.fit_polytope(x, a, [0.49 * w, 0.49 * w]).fits


# Bad input ---------------------------------------------------------------------------------


def test_bad_geometry_input_names_the_argument() -> None:
    x = np.zeros((4, 3))
    x[1, 0] = 1.0
    cases = [
        (lambda: tr.width(x, [0, 0, 0]), "direction"),
        (lambda: tr.width(x, [[1, 0, 0], [0, 0, 0]]), "direction"),
        (lambda: tr.width(x, [1, np.nan, 0]), "direction"),
        (lambda: tr.width(x, [1, 0]), "direction"),
        (lambda: tr.width(np.zeros((4, 2)), [1, 0, 0]), "positions"),
        (lambda: tr.width(np.zeros((0, 3)), [1, 0, 0]), "positions"),
        (lambda: tr.width(x + np.inf, [1, 0, 0]), "positions"),
        (lambda: tr.width(x, [1, 0, 0], threads=0), "threads"),
        (lambda: tr.fits(x, [1, 0, 0], -1.0), "h"),
        (lambda: tr.fits(x, [1, 0, 0], np.nan), "h"),
        (lambda: tr.svd_opening(np.zeros(3)), "positions"),
        (lambda: tr.min_width_opening(np.zeros((2, 3, 4))), "positions"),
        (lambda: tr.fit_polytope(x, np.eye(2), [1, 1]), "A"),
        (lambda: tr.fit_polytope(x, np.eye(3), [1, 1]), "b"),
        (lambda: tr.fit_polytope(x, np.eye(3), [1, 1, np.nan]), "b"),
        (lambda: tr.fit_polytope(x, np.diag([1.0, np.inf, 1.0]), [1, 1, 1]), "A"),
        (lambda: tr.fit_polytope(np.stack([x, x]), np.eye(3), [1, 1, 1]), "positions"),
        # The integer rule, and real arrays only (issue 10).
        (lambda: tr.width(x, [1, 0, 0], threads=10**6), "threads"),
        (lambda: tr.width(x, [1, 0, 0], threads=-1), "threads"),
        (lambda: tr.svd_opening(x, threads=1.5), "threads"),
        (lambda: tr.min_width_opening(x, threads=True), "threads"),
        (lambda: tr.width(x + 0j, [1, 0, 0]), "positions"),
        (lambda: tr.width(x, [1, 1j, 0]), "direction"),
        (lambda: tr.fits(x, [1, 0, 0], 1 + 1j), "h"),
        (lambda: tr.fit_polytope(x, np.eye(3) * 1j, [1, 1, 1]), "A"),
        (lambda: tr.fit_with_rotation(x, [0, 0, 1j], 1.0), "direction"),
        (lambda: tr.width(["a", "b", "c"], [1, 0, 0]), "positions"),
    ]
    for call, argument in cases:
        with pytest.raises(TensegrityInputError, match=f"^{argument}:"):
            call()


def test_bad_fitting_input_names_the_argument(six_bar: tr.Structure, pool: tuple) -> None:
    rest, x, ok = pool
    d, h = np.eye(3), np.full(3, 0.5)
    cases = [
        (lambda: tr.best_fit(six_bar, rest[:0], x[:0], d, h), "pool_positions"),
        (lambda: tr.best_fit(six_bar, rest[:5], x, d, h), "pool_rest_lengths"),
        (lambda: tr.best_fit(six_bar, rest, x[:, :5], d, h), "pool_positions"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h[:2]), "widths"),
        (lambda: tr.best_fit(six_bar, rest, x, d, [0.5, 0.0, 0.5]), "widths"),
        (lambda: tr.best_fit(six_bar, rest, x, d, [0.5, np.inf, 0.5]), "widths"),
        (lambda: tr.best_fit(six_bar, rest, x, np.zeros((3, 3)), h), "directions"),
        (lambda: tr.best_fit(six_bar, rest, x, d[:, :2], h), "directions"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, criterion="energy"), "criterion"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, usable=ok[:3]), "usable"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, usable=ok.astype(int)), "usable"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, clearance=1.0), "clearance"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, clearance=-0.1), "clearance"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, threads=0), "threads"),
        (lambda: tr.best_fit(six_bar, -rest, x, d, h), "pool_rest_lengths"),
        (lambda: tr.best_fit(six_bar, rest, x * np.nan, d, h), "pool_positions"),
        (lambda: tr.criterion_costs(six_bar, rest, x, "volume"), "criterion"),
        (lambda: tr.narrowest_along(x[:0], d), "pool_positions"),
        (lambda: tr.narrowest_along(x[0], d), "pool_positions"),
        (lambda: tr.narrowest_along(x, [0, 0, 0]), "directions"),
        (lambda: tr.narrowest_along(x, d, np.zeros(len(x), bool)), "usable"),
        (lambda: tr.narrowest_along(x, d, threads=2**64), "threads"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, threads=np.float32(2)), "threads"),
        (lambda: tr.best_fit(six_bar, rest + 0j, x, d, h), "pool_rest_lengths"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h + 0j), "widths"),
        # The real rule, and structures only: were raw float() errors and AttributeErrors.
        (lambda: tr.best_fit(six_bar, rest, x, d, h, clearance="0.1"), "clearance"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, clearance=True), "clearance"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, clearance=None), "clearance"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, clearance=[0.1]), "clearance"),
        (lambda: tr.best_fit(None, rest, x, d, h), "structure"),
        (lambda: tr.criterion_costs(5, rest, x), "structure"),
        (lambda: tr.best_fit(six_bar, rest, x, d, h, usable=["yes"] * len(x)), "usable"),
    ]
    for call, argument in cases:
        with pytest.raises(TensegrityInputError, match=f"^{argument}:"):
            call()


def test_rotation_fit_turns_the_narrowest_direction_onto_the_normal(robot) -> None:
    rng = np.random.default_rng(5)
    rest = robot.full_rest_lengths(rng.uniform(0.2, 0.3, (20, 24)))
    x = tr.solve_equilibrium(robot, rest).positions
    a = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    fit = tr.fit_with_rotation(x, a, 0.42)
    for k in range(20):
        r = fit.rotation[k]
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        # The turned shape is the same shape (distances kept) with min width along a.
        d0 = np.linalg.norm(x[k][:, None] - x[k][None], axis=-1)
        d1 = np.linalg.norm(fit.rotated[k][:, None] - fit.rotated[k][None], axis=-1)
        np.testing.assert_allclose(d0, d1, atol=1e-12)
        s = fit.rotated[k] @ a
        assert s.max() - s.min() == pytest.approx(fit.min_width[k], abs=1e-12)
    # Turning never hurts: whatever fits frozen also fits with rotation.
    frozen = tr.fits(x, a, 0.42)
    assert (fit.fits | ~frozen).all()
    np.testing.assert_array_equal(fit.fits, fit.min_width <= 0.42)
    with pytest.raises(tr.TensegrityInputError, match="h"):
        tr.fit_with_rotation(x, a, 0.0)
    for bad in ("0.5", None, True, [0.5], 0.5j):  # was a raw TypeError, or True taken as 1
        with pytest.raises(tr.TensegrityInputError, match="^h: must be a real number"):
            tr.fit_with_rotation(x, a, bad)
    np.testing.assert_array_equal(tr.fit_with_rotation(x, a, np.float32(0.42)).fits, fit.fits)


@pytest.mark.parametrize("bad", [[0.0, 0.0, 0.0], [np.nan, 0.0, 1.0], [1.0, 0.0]])
def test_rotations_refuse_degenerate_directions(bad):
    with pytest.raises(tr.TensegrityInputError, match="source"):
        tr.rotation_between(bad, [0.0, 0.0, 1.0])
    with pytest.raises(tr.TensegrityInputError, match="target"):
        tr.rotation_between([0.0, 0.0, 1.0], bad)
    with pytest.raises(tr.TensegrityInputError, match="direction"):
        tr.fit_with_rotation(tr.six_bar().nominal_positions, bad, 0.5)
