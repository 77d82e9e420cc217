"""Cables that cannot push: slack flags (equilibria, pools, morphing) and the tension-only
cable law, checked against independent numpy computations."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import polars as pl
import pytest

import tensegrity_rs as tr
from conftest import numpy_forces
from tensegrity_rs.cables import compare_cable_laws, main
from tensegrity_rs.morphing import certify

# Sample 255 of a spread-0.1 pool (seed 0): under the linear law cable 9 ends 0.0045
# shorter than its rest length (it pushes).
SPREAD, PUSHING = 0.1, 255


@pytest.fixture(scope="module")
def wide_pool() -> tr.Pool:
    return tr.generate_pool(tr.six_bar(), 400, spread=SPREAD, seed=0, progress=False)


@pytest.fixture(scope="module")
def taut_law() -> tr.Structure:
    return tr.six_bar().with_cable_law("tension_only")


def lengths(s: tr.Structure, x: np.ndarray) -> np.ndarray:
    i, j = s.members.T
    return np.linalg.norm(x[..., i, :] - x[..., j, :], axis=-1)


def tension_only_forces(s: tr.Structure, x: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Net node forces with cables carrying mu max(0, l - rho): the linear forces of the
    structure with every slack cable's rest length raised to its length (no force)."""
    length = lengths(s, x)
    effective = np.where(~s.is_rod & (length < rest), length, rest)
    return numpy_forces(s, x, effective)


def test_slack_flags_are_the_cables_shorter_than_their_rest_length(wide_pool):
    s = tr.six_bar()
    eq = tr.solve_equilibrium(s, wide_pool.rest_lengths)
    expected = (lengths(s, eq.positions) < wide_pool.rest_lengths) & ~s.is_rod
    assert expected.any() and not expected[:, s.is_rod].any()
    assert np.array_equal(eq.slack, expected)
    assert np.array_equal(eq.taut, ~expected.any(axis=1))
    assert np.flatnonzero(eq.slack[PUSHING]).tolist() == [9]
    one = tr.solve_equilibrium(s, wide_pool.rest_lengths[PUSHING])
    assert one.slack.shape == (30,) and "slack=[9]" in repr(one)
    assert "taut=" in repr(eq)


def test_the_tension_only_equilibrium_balances_with_slack_cables_carrying_nothing(
    wide_pool, taut_law
):
    s, rest = tr.six_bar(), wide_pool.rest_lengths[PUSHING]
    linear = tr.solve_equilibrium(s, rest)
    eq = tr.solve_equilibrium(taut_law, rest)
    assert eq.converged and eq.stable and np.flatnonzero(eq.slack).tolist() == [9]
    # Independent force balance: zero with cable 9 carrying nothing, not zero if it pushed.
    assert np.abs(tension_only_forces(s, eq.positions, rest)).max() <= 1e-9
    assert np.abs(numpy_forces(s, eq.positions, rest)).max() > 0.1
    assert np.allclose(tr.forces(taut_law, eq.positions, rest),
                       tension_only_forces(s, eq.positions, rest), atol=1e-12)  # fmt: skip
    # No cable pushes: every cable force mu max(0, l - rho) >= 0, and the linear
    # equilibrium is out of balance under the tension-only law.
    assert np.abs(tension_only_forces(s, linear.positions, rest)).max() > 0.1
    assert np.abs(eq.positions - linear.positions).max() > 1e-3


def test_with_every_cable_taut_the_laws_agree_and_derivatives_match_differences(taut_law):
    s = tr.six_bar()
    rest = tr.generate_pool(s, 20, spread=0.05, seed=3, progress=False).rest_lengths
    a = tr.solve_equilibrium(s, rest, tol=1e-12, method="reference")
    b = tr.solve_equilibrium(taut_law, rest, tol=1e-12)
    assert a.taut.all() and b.ok.all()
    assert np.abs(a.positions - b.positions).max() <= 1e-12
    # At a shape with slack cables (away from the kink): forces are minus the energy's
    # central differences, and the Hessian is symmetric and the forces' differences.
    x = s.nominal_positions + 0.01 * np.sin(np.arange(36.0)).reshape(12, 3)
    rho = np.where(s.is_rod, 0.5, lengths(s, x) * np.where(np.arange(30) % 5 == 0, 1.1, 0.95))
    f, h, eps = tr.forces(taut_law, x, rho), tr.stiffness_matrix(taut_law, x, rho), 1e-6
    assert np.array_equal(h, h.T)
    for k in range(36):
        dx = np.zeros(36)
        dx[k] = eps
        xp, xm = x + dx.reshape(12, 3), x - dx.reshape(12, 3)
        de = tr.energy(taut_law, xp, rho) - tr.energy(taut_law, xm, rho)
        assert abs(-de / (2 * eps) - f.reshape(-1)[k]) < 1e-7
        dg = -(tr.forces(taut_law, xp, rho) - tr.forces(taut_law, xm, rho)) / (2 * eps)
        assert np.abs(dg.reshape(-1) - h[:, k]).max() < 1e-5


def test_rigid_motions_leave_the_tension_only_solve_unchanged(wide_pool, taut_law):
    rest = wide_pool.rest_lengths[PUSHING]
    body = tr.solve_equilibrium(taut_law, rest).positions
    c, s_ = np.cos(0.7), np.sin(0.7)
    turn = np.array([[c, 0, -s_], [0, 1, 0], [s_, 0, c]])
    moved = taut_law.nominal_positions @ turn.T + [0.3, -1.0, 0.2]
    again = tr.solve_equilibrium(taut_law, rest, initial=moved)
    assert again.ok and np.abs(again.positions - body).max() <= 1e-9
    e = tr.energy(taut_law, body, rest)
    assert abs(tr.energy(taut_law, body @ turn.T + 1.0, rest) - e) <= 1e-12 * e


def test_pools_flag_slack_and_leave_it_out_of_usable_unless_kept(gen, wide_pool, tmp_path):
    pool, s = wide_pool, tr.six_bar()
    expected = (lengths(s, pool.positions) < pool.rest_lengths) & ~s.is_rod
    assert np.array_equal(pool.slack, expected)
    taut = ~expected.any(axis=1)
    ok = pool.frame["converged"].to_numpy() & pool.frame["stable"].to_numpy()
    assert np.array_equal(pool.usable, ok & taut) and not pool.keep_slack
    c = pool.counts
    assert (c["slack"], c["usable"]) == (int((~taut).sum()), int((ok & taut).sum()))
    assert pool.metadata["keep_slack"] is False
    assert pool.frame.filter(~pl.col("slack").arr.any()).height == int(taut.sum())
    # Labels never use a slack sample.
    labels = tr.label_openings(pool, 300, seed=1, progress=False)
    used = labels.frame["sample_id"].drop_nulls().to_numpy()
    assert taut[np.searchsorted(pool.sample_id, used)].all()
    kept = tr.generate_pool(s, 400, spread=SPREAD, seed=0, keep_slack=True, progress=False)
    assert kept.keep_slack and kept.counts["usable"] == int(ok.sum())
    assert kept.frame.equals(pool.frame) and kept.metadata["keep_slack"] is True
    with pytest.raises(tr.TensegrityInputError, match="keep_slack: must be True or False"):
        tr.generate_pool(s, 4, keep_slack=1, progress=False)
    # The Rust CLI writes the same table and metadata, --keep-slack included; it reads back.
    for flag, py in (([], pool), (["--keep-slack"], kept)):
        out = tmp_path / f"gen{len(flag)}.parquet"
        args = ["pool", "--count", "400", "--spread", str(SPREAD), "--seed", "0", "--quiet"]
        r = subprocess.run([gen, *args, *flag, out], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert pl.read_parquet(out).equals(py.frame)
        assert pl.read_parquet_metadata(out)["tensegrity_rs"] == py._text
        back = tr.Pool.read(py.write(tmp_path / f"py{len(flag)}.parquet"))
        assert np.array_equal(back.usable, py.usable)


def test_an_older_pool_reads_with_slack_derived_and_its_old_usable_rule(tmp_path):
    """A schema version 1 pool (tests/data/v1, no slack column, every converged and stable
    sample usable): the slack column is derived from its rows, its counts still verify."""
    s, path = tr.six_bar(), Path(__file__).parent / "data" / "v1" / "pool.parquet"
    pool = tr.Pool.read(path)
    assert "slack" not in pool.counts and pool.keep_slack
    expected = (lengths(s, pool.positions) < pool.rest_lengths) & ~s.is_rod
    assert np.array_equal(pool.slack, expected)
    ok = (pool.frame["converged"] & pool.frame["stable"]).to_numpy()
    assert np.array_equal(pool.usable, ok) and pool.counts["usable"] == int(ok.sum())
    # Written again: schema version 3, its usable rule (keep slack) kept, slack counted.
    again = tr.Pool.read(pool.write(tmp_path / "again.parquet"))
    assert again.metadata["schema_version"] == 3 and again.keep_slack
    assert again.counts["slack"] == int(expected.any(axis=1).sum())
    assert again.frame.equals(pool.frame)


def test_cable_law_is_part_of_the_structure_its_files_and_metadata(taut_law, tmp_path):
    s = tr.six_bar()
    assert s.cable_law == "linear" and taut_law.cable_law == "tension_only"
    assert taut_law.difference(s) == "cable_law" and taut_law.digest != s.digest
    assert taut_law.with_cable_law("linear").digest == s.digest
    assert "cable_law=tension_only" in repr(taut_law) and "cable_law" not in repr(s)
    assert np.array_equal(taut_law.nominal_positions, s.nominal_positions)
    back = tr.Structure.from_file(taut_law.write(tmp_path / "t.json"))
    assert back == taut_law and back.cable_law == "tension_only"
    assert '"cable_law"' not in s.write(tmp_path / "s.json").read_text()
    pool = tr.generate_pool(taut_law, 8, progress=False)
    assert pool.metadata["structure"]["cable_law"] == "tension_only"
    assert tr.Pool.read(pool.write(tmp_path / "p.parquet")).structure == taut_law
    with pytest.raises(tr.TensegrityInputError, match='its "cable_law" differs'):
        tr.Pool.read(tmp_path / "p.parquet", structure=s)
    with pytest.raises(tr.TensegrityInputError, match="cable_law: must be one of linear"):
        s.with_cable_law("slack")  # type: ignore[arg-type]
    text = (
        s.write(tmp_path / "bad.json")
        .read_text()
        .replace('"actuated"', '"cable_law": 3, "actuated"')
    )
    (tmp_path / "bad.json").write_text(text)
    with pytest.raises(tr.TensegrityInputError, match=r"bad\.json: cable_law"):
        tr.Structure.from_file(tmp_path / "bad.json")


def test_certified_morphs_have_no_slack_cable_and_the_comparison_counts_it(wide_pool, capsys):
    s = tr.six_bar()
    a = np.array([[0.0, 0.0, 1.0]])
    out = certify(s, s.rest_lengths[None], a, [0.9 * tr.width(s.nominal_positions, a[0])])
    assert out.slack.shape == (1, 30) and not out.slack.any() and out.fitted.all()
    c = compare_cable_laws(s, wide_pool.rest_lengths)
    eq = tr.solve_equilibrium(s, wide_pool.rest_lengths)
    assert c.samples == 400 and c.linear_slack == int((~eq.taut).sum()) > 0
    assert c.changed == c.linear_slack and c.tension_only_ok == 400
    assert 1e-3 < c.largest_displacement < 0.1
    assert main(["--count", "64", "--spread", "0.1"]) == 0
    assert "| equilibrium changed" in capsys.readouterr().out


def test_a_tension_only_structure_pickles_with_its_law() -> None:
    # Ray ships structures to workers by pickle: the law must travel with the model.
    import pickle

    six = tr.six_bar()
    arrays = (six.members, six.is_rod, six.stiffness, six.rest_lengths)
    s = tr.Structure.from_nominal(*arrays, six.nominal_positions, six.actuated,
                                  cable_law="tension_only")  # fmt: skip
    back = pickle.loads(pickle.dumps(s))
    assert back == s and back.cable_law == "tension_only" and back != six
    # ... and so must the validity rules.
    ruled = s.with_rules(rod_radius=0.01, actuator_limits=(0.2, 0.3))
    back = pickle.loads(pickle.dumps(ruled))
    assert back == ruled and (back.rod_radius, back.actuator_limits) == (0.01, (0.2, 0.3))
