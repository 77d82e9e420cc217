"""Rod clearance, actuator limits and the narrowest passable gap (docs/physics.md)."""

from __future__ import annotations

import numpy as np
import pytest

import tensegrity_rs as tr
from tensegrity_rs import _core
from tensegrity_rs.morphing import certify, replay_path
from tensegrity_rs.passability import narrowest_reachable, sphere_directions

ROD_PAIRS = [(j, k) for j in range(24, 30) for k in range(j + 1, 30)]


def grid_distance(x: np.ndarray, structure: tr.Structure, steps: int = 401) -> tuple[float, float]:
    """Smallest rod distance on a (steps x steps) grid of both segment parameters, and how
    far the true minimum can lie below it (half a grid cell times the segment lengths)."""
    u = np.linspace(0.0, 1.0, steps)
    best, slack = np.inf, 0.0
    for j, k in ROD_PAIRS:
        (p0, p1), (q0, q1) = x[structure.members[j]], x[structure.members[k]]
        p = p0 + u[:, None] * (p1 - p0)
        q = q0 + u[:, None] * (q1 - q0)
        d = np.linalg.norm(p[:, None, :] - q[None, :, :], axis=2).min()
        if d < best:
            best = d
            slack = 0.5 / (steps - 1) * (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0))
    return float(best), float(slack)


def test_rod_distance_matches_a_grid_search_on_random_parallel_and_crossing_rods() -> None:
    s = tr.six_bar()
    rng = np.random.default_rng(3)
    configs = [rng.normal(size=(12, 3)) for _ in range(6)]
    parallel = rng.normal(size=(12, 3))
    parallel[3] = parallel[2] + (parallel[1] - parallel[0])  # rods 24 and 25 parallel
    crossing = rng.normal(size=(12, 3))
    c = crossing[0].copy()  # rods 24 and 25 cross at c: distance 0
    crossing[:4] = c - [2, 0, 0], c + [2, 0, 0], c + [0, 1, 0], c - [0, 1, 0]
    configs += [parallel, crossing]
    got = _core.min_rod_distance(s._core, np.stack(configs), None)
    for x, d in zip(configs, got):
        want, slack = grid_distance(x, s)
        assert want - slack - 1e-12 <= d <= want + 1e-12
    assert got[-1] < 1e-12


def test_rod_distance_is_invariant_under_rigid_motions() -> None:
    s = tr.six_bar()
    x = tr.solve_equilibrium(s, s.full_rest_lengths(np.linspace(0.18, 0.32, 24))).positions
    q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    moved = x @ q.T + [1.0, -2.0, 0.5]
    d = _core.min_rod_distance(s._core, np.stack([x, moved]), 2)
    assert abs(d[0] - d[1]) < 1e-12 and d[0] > 2 * s.rod_radius


def test_rules_have_stated_defaults_and_bad_values_name_their_argument(tmp_path) -> None:
    s = tr.six_bar()
    assert s.rod_radius == 0.5 / 80 and s.actuator_limits == (0.15, 0.35)
    # The defaults add nothing to the identity: digests from before the rules still match.
    assert s == tr.six_bar() and s.with_rules(rod_radius=0.01) != s
    for kwargs, argument in [
        ({"rod_radius": -0.01}, "rod_radius"),
        ({"rod_radius": 0.2}, "rod_radius"),  # the nominal rods are 0.122 apart
        ({"actuator_limits": (0.26, 0.3)}, "actuator_limits"),  # nominal 0.25 excluded
        ({"actuator_limits": (0.3, 0.2)}, "actuator_limits"),
    ]:
        with pytest.raises(tr.TensegrityInputError, match=f"^{argument}:"):
            s.with_rules(**kwargs)
    from tensegrity_rs.passability import min_rod_distance
    from tensegrity_rs.windows import Window, certify_windows

    window = Window.rectangle([0, 0, 0], [1, 0, 0], 0.42, 0.42)
    for call in (lambda: min_rod_distance(5, s.nominal_positions),
                 lambda: narrowest_reachable(5, [[0.0, 0.0, 1.0]]),
                 lambda: certify_windows(5, s.rest_lengths[None], [window])):  # fmt: skip
        with pytest.raises(tr.TensegrityInputError, match="^structure: must be a"):
            call()
    ruled = s.with_rules(rod_radius=0.02, actuator_limits=(0.2, 0.3))
    back = tr.Structure.from_file(ruled.write(tmp_path / "r.json"))
    assert back == ruled and back.rod_radius == 0.02 and back.actuator_limits == (0.2, 0.3)
    assert '"version": 2' in (tmp_path / "r.json").read_text()


def test_certify_and_ik_keep_rods_apart_and_actuators_in_their_limits() -> None:
    s = tr.six_bar()
    a = sphere_directions(8)
    h = 0.7 * tr.width(s.nominal_positions, a)
    free = certify(s.with_rules(rod_radius=0.0), np.tile(s.rest_lengths, (8, 1)), a, h)
    r = 0.05
    ruled = s.with_rules(rod_radius=r)
    out = certify(ruled, np.tile(s.rest_lengths, (8, 1)), a, h)
    closest = _core.min_rod_distance(s._core, free.positions[free.fitted], None)
    assert (closest < 2 * r).sum() >= 2, "without the rule rods come within 2r"
    for k in np.flatnonzero(out.fitted):
        replay = replay_path(ruled, out.path[k], a[k], h[k])
        assert replay.fits and replay.clear.all()
        assert grid_distance(out.positions[k], s)[0] >= 2 * r - 1e-12
        u = out.path[k][:, s.actuated_indices]
        assert ((u >= 0.15) & (u <= 0.35)).all()
    # IK: a target far away pulls the actuators to their limits, not beyond.
    ik = tr.inverse_kinematics(s, [1.0], s.output_matrix([0], axes=[2]))
    u = ik.rest_lengths[s.actuated_indices]
    assert ik.stable and u.min() >= 0.15 and u.max() <= 0.35 and np.isclose(u, 0.35).any()


def test_the_narrowest_reachable_width_is_certified_and_at_most_the_pools() -> None:
    s = tr.six_bar()
    pool = tr.generate_pool(s, 200, spread=0.1, seed=4, progress=False)
    a = sphere_directions(4)
    reach = narrowest_reachable(s, a, pool, starts=2)
    assert (reach.width <= reach.pool_width + 1e-12).all()
    for k in range(len(a)):
        replay = replay_path(s, reach.path[k], a[k], reach.width[k] + 1e-12)
        assert replay.fits and abs(replay.width[-1] - reach.width[k]) < 1e-9
        assert abs(tr.width(reach.positions[k], a[k]) - reach.width[k]) < 1e-9


def test_cannot_fit_comes_with_the_robots_limit_along_the_direction() -> None:
    s = tr.six_bar()
    a = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    nominal = tr.width(s.nominal_positions, a[1])
    # One gap far below anything reachable, one the nominal shape passes.
    out = certify(s, np.tile(s.rest_lengths, (2, 1)), a, [0.01, 1.1 * nominal], explain=True)
    assert out.source.tolist() == ["cannot_fit", "proposal"]
    assert np.isnan(out.limit[1]) and out.limit[0] > 0.01
    # The limit is the width the gap search certifies along that direction.
    alone = narrowest_reachable(s, a[:1])
    assert out.limit[0] == pytest.approx(alone.width[0], abs=1e-12)
    assert out.limit[0] <= out.width[0] + 1e-12  # never wider than what the repair reached
    assert "cannot_fit_limit" in repr(out)
    assert certify(s, s.rest_lengths[None], a[:1], [0.01]).limit.size == 0
    with pytest.raises(tr.TensegrityInputError, match="explain"):
        certify(s, s.rest_lengths[None], a[:1], [0.01], explain=1)
    other = tr.generate_pool(tr.prism(4), 20, progress=False)
    with pytest.raises(tr.TensegrityInputError, match="pool: is of another structure"):
        certify(s, s.rest_lengths[None], a[:1], [0.01], explain=True, pool=other)


def test_a_predictor_checkpoint_keeps_the_structures_rules(tmp_path) -> None:
    pytest.importorskip("torch")
    from tensegrity_rs.predictor import OutputCodec, Predictor, StackedMLP

    ruled = tr.six_bar().with_rules(rod_radius=0.01, actuator_limits=(0.2, 0.3))
    codec = OutputCodec(np.zeros(7), np.ones(7), np.full(60, 0.25), np.ones(60))
    p = Predictor(ruled, StackedMLP([0], 7, (3,), 60), codec, "sign_invariant", "regression")
    back = Predictor.load(p.save(tmp_path / "p"))
    assert back.structure == ruled and back.structure.actuator_limits == (0.2, 0.3)
