"""The model: presets, properties, the paper's matrices, validation of custom structures."""

from __future__ import annotations

import numpy as np
import pytest

import tensegrity_rs as tr
from conftest import numpy_forces

CABLES = [(0, 4), (0, 5), (0, 8), (0, 10), (1, 6), (1, 7), (1, 8), (1, 10), (2, 4), (2, 5),
          (2, 9), (2, 11), (3, 6), (3, 7), (3, 9), (3, 11), (4, 8), (4, 9), (5, 10), (5, 11),
          (6, 8), (6, 9), (7, 10), (7, 11)]  # fmt: skip
RODS = [(0, 1), (2, 3), (4, 5), (6, 7), (8, 9), (10, 11)]


def test_six_bar_matches_the_architecture(robot: tr.Structure) -> None:
    assert robot.num_nodes == 12 and robot.num_members == 30
    assert [tuple(m) for m in robot.members] == CABLES + RODS
    assert robot.is_rod.tolist() == [False] * 24 + [True] * 6
    assert robot.actuated.tolist() == [True] * 24 + [False] * 6
    np.testing.assert_array_equal(robot.stiffness, [100.0] * 24 + [1000.0] * 6)
    np.testing.assert_array_equal(robot.rest_lengths, [0.25] * 24 + [0.5] * 6)


def test_nominal_six_bar_is_a_regular_icosahedron(robot: tr.Structure) -> None:
    x = robot.nominal_positions
    lengths = np.linalg.norm(x[robot.members[:, 0]] - x[robot.members[:, 1]], axis=1)
    assert np.ptp(lengths[:24]) < 1e-9  # every cable equal
    assert np.ptp(lengths[24:]) < 1e-9  # every rod equal
    assert lengths[0] == pytest.approx(0.2989, abs=1e-4)
    assert lengths[24] == pytest.approx(0.4880, abs=1e-4)
    # An icosahedron: every node at the same distance from the centroid, centroid at 0.
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-12)
    radii = np.linalg.norm(x, axis=1)
    assert np.ptp(radii) < 1e-9


def test_paper_matrices(robot: tr.Structure) -> None:
    c = robot.connectivity_matrix()
    assert c.shape == (30, 12)
    np.testing.assert_array_equal(np.abs(c).sum(axis=1), 2.0)
    m = robot.stiffness_node_matrix()
    r = robot.rest_length_node_matrix()
    for mat in (m, r):
        np.testing.assert_array_equal(mat, mat.T)
        np.testing.assert_array_equal(np.diag(mat), 0.0)
    assert m[0, 4] == 100.0 and m[0, 1] == 1000.0 and m[0, 2] == 0.0
    assert r[0, 4] == 0.25 and r[0, 1] == 0.5
    # The incidence matrix gives member vectors: C X.
    x = robot.nominal_positions
    np.testing.assert_allclose(c @ x, x[robot.members[:, 0]] - x[robot.members[:, 1]])
    b, n = robot.control_matrix(), robot.null_space_basis()
    assert b.shape == (24, 30) and n.shape == (6, 30)
    np.testing.assert_allclose(np.vstack([b, n]) @ np.vstack([b, n]).T, np.eye(30))
    rho = robot.rest_lengths
    np.testing.assert_array_equal(b @ rho, 0.25)
    np.testing.assert_array_equal(n @ rho, 0.5)
    out = robot.output_matrix([3, 7], axes=[0, 2])
    np.testing.assert_array_equal(out @ x.reshape(-1), [x[3, 0], x[3, 2], x[7, 0], x[7, 2]])


def test_full_rest_lengths_holds_the_passive_members(robot: tr.Structure) -> None:
    u = np.linspace(0.2, 0.3, 24)
    full = robot.full_rest_lengths(np.stack([u, u]))
    assert full.shape == (2, 30)
    np.testing.assert_array_equal(full[:, :24], [u, u])
    np.testing.assert_array_equal(full[:, 24:], 0.5)
    with pytest.raises(ValueError, match="actuated_rest_lengths"):
        robot.full_rest_lengths(np.ones(23))


def test_with_actuated(robot: tr.Structure) -> None:
    flags = np.arange(30) < 10
    s = robot.with_actuated(flags)
    np.testing.assert_array_equal(s.actuated, flags)
    np.testing.assert_array_equal(s.nominal_positions, robot.nominal_positions)
    with pytest.raises(ValueError, match="actuated"):
        robot.with_actuated(np.ones(29, bool))


@pytest.mark.parametrize("p", [3, 4, 6, 12])
def test_prism_is_a_stable_prestressed_equilibrium(p: int) -> None:
    s = tr.prism(p)
    assert s.num_nodes == 2 * p and s.num_members == 4 * p
    assert int(s.is_rod.sum()) == p and len(s.actuated_indices) == p
    eq = tr.solve_equilibrium(s, s.rest_lengths)
    assert eq.converged and eq.stable
    x = s.nominal_positions
    lengths = np.linalg.norm(x[s.members[:, 0]] - x[s.members[:, 1]], axis=1)
    tension = s.stiffness * (lengths - s.rest_lengths)
    assert (tension[~s.is_rod] > 0).all(), "cables must be in tension"
    assert (tension[s.is_rod] < 0).all(), "rods must be in compression"


def test_prism_needs_three_struts() -> None:
    with pytest.raises(ValueError, match="p"):
        tr.prism(2)


def test_prism_size_is_bounded_by_stability_not_by_a_crash() -> None:
    # From p = 511 the softest mode is below the solver's stability threshold (issue 10:
    # every p >= 511 failed, and 2**31 aborted the process on allocation).
    assert tr.prism(np.int64(510)).num_nodes == 1020
    for p in (511, 2**31, 2**70, -3, 3.0, True):
        with pytest.raises(tr.TensegrityInputError, match=r"p: must be an integer in \[3, 510\]"):
            tr.prism(p)


def custom_args(robot: tr.Structure) -> dict:
    return dict(
        members=robot.members.copy(),
        is_rod=robot.is_rod,
        stiffness=robot.stiffness.copy(),
        rest_lengths=robot.rest_lengths.copy(),
        initial_guess=robot.nominal_positions.copy(),
        actuated=robot.actuated,
    )


def test_custom_structure_from_arrays_reproduces_the_preset(robot: tr.Structure) -> None:
    s = tr.Structure(**custom_args(robot))
    np.testing.assert_allclose(s.nominal_positions, robot.nominal_positions, atol=1e-10)


@pytest.mark.parametrize(
    ("field", "change", "message"),
    [
        ("members", lambda a: a.__setitem__((0, 1), 12), "members.*outside"),
        ("members", lambda a: a.__setitem__((0, 1), 0), "members.*itself"),
        ("members", lambda a: a.__setitem__(1, a[0]), "members.*duplicates"),
        ("members", lambda a: a.__setitem__((0, 0), -1), "members.*negative"),
        ("stiffness", lambda a: a.__setitem__(0, 0.0), "stiffness"),
        ("stiffness", lambda a: a.__setitem__(0, -5.0), "stiffness"),
        ("stiffness", lambda a: a.__setitem__(0, np.nan), "stiffness"),
        ("rest_lengths", lambda a: a.__setitem__(3, -0.1), "rest_lengths"),
        ("rest_lengths", lambda a: a.__setitem__(3, np.inf), "rest_lengths"),
        ("initial_guess", lambda a: a.__setitem__((2, 1), np.nan), "initial_guess"),
        ("initial_guess", lambda a: a.__setitem__(4, a[0]), "initial_guess.*zero length"),
        ("members", lambda a: a.astype(float), "members: must be integers, got dtype float64"),
        ("members", lambda a: a.astype(bool), "members: must be integers, got dtype bool"),
        ("members", lambda a: a.astype(np.uint64) + 2**63, "members: values must be at most"),
        ("stiffness", lambda a: a + 0j, "stiffness.*complex"),
        ("initial_guess", lambda a: a.astype(complex), "initial_guess.*complex"),
    ],
)
def test_bad_structures_raise_clear_errors(robot, field, change, message) -> None:
    args = custom_args(robot)
    changed = change(args[field])  # in place, or a converted copy
    if changed is not None:
        args[field] = changed
    with pytest.raises(tr.TensegrityInputError, match=message):
        tr.Structure(**args)


def test_bad_shapes_raise_clear_errors(robot: tr.Structure) -> None:
    args = custom_args(robot)
    args["stiffness"] = args["stiffness"][:-1]
    with pytest.raises(ValueError, match="stiffness"):
        tr.Structure(**args)
    args = custom_args(robot)
    args["members"] = args["members"][:, :1]
    with pytest.raises(ValueError, match="members"):
        tr.Structure(**args)
    args = custom_args(robot)
    args["initial_guess"] = args["initial_guess"][:, :2]
    with pytest.raises(ValueError, match="initial_guess"):
        tr.Structure(**args)


def test_index_arguments_follow_the_integer_rule(robot: tr.Structure) -> None:
    members = robot.members.astype(float)
    members[0, 1] = 1.7  # used to be truncated to node 1
    with pytest.raises(tr.TensegrityInputError, match="members: must be integers"):
        tr.Structure(**{**custom_args(robot), "members": members})
    assert robot.output_matrix([np.int64(0)], axes=[np.uint8(2)])[0, 2] == 1.0
    for nodes, axes, message in [([1.7], [0], "nodes"), ([12], [0], "nodes"), ([0], [3], "axes"),
                                 ([0], [True], "axes"), ([-1], [0], "nodes")]:  # fmt: skip
        with pytest.raises(
            tr.TensegrityInputError, match=f"{message}: must be (an integer in|integers,)"
        ):
            robot.output_matrix(nodes, axes)
    with pytest.raises(tr.TensegrityInputError, match="actuated_rest_lengths.*complex"):
        robot.full_rest_lengths(np.full(24, 0.25 + 0j))


def stored_arrays(s: tr.Structure) -> dict:
    """The arrays a file or checkpoint stores, nominal positions included."""
    return dict(
        members=s.members,
        is_rod=s.is_rod,
        stiffness=s.stiffness,
        rest_lengths=s.rest_lengths,
        nominal_positions=s.nominal_positions,
        actuated=s.actuated,
    )


def test_from_nominal_keeps_stored_positions_and_verifies_them(robot: tr.Structure) -> None:
    back = tr.Structure.from_nominal(**stored_arrays(robot))
    np.testing.assert_array_equal(back.nominal_positions, robot.nominal_positions)
    assert back == robot and hash(back) == hash(robot) and back.digest == robot.digest
    # An independent check of what was accepted: the numpy forces vanish at the nominal.
    assert np.abs(numpy_forces(back, back.nominal_positions, back.rest_lengths)).max() < 1e-8
    # Tampered: one node moved by 1e-6, then re-centred (so only the balance is wrong).
    x = robot.nominal_positions.copy()
    x[3, 1] += 1e-6
    x -= x.mean(axis=0)
    with pytest.raises(tr.TensegrityInputError, match="nominal_positions: .*net node force"):
        tr.Structure.from_nominal(**{**stored_arrays(robot), "nominal_positions": x})
    with pytest.raises(tr.TensegrityInputError, match="nominal_positions: are not centred"):
        tr.Structure.from_nominal(
            **{**stored_arrays(robot), "nominal_positions": robot.nominal_positions + 1e-6}
        )
    with pytest.raises(tr.TensegrityInputError, match=r"nominal_positions: must have shape"):
        tr.Structure.from_nominal(
            **{**stored_arrays(robot), "nominal_positions": robot.nominal_positions[:, :2]}
        )
    # The same wrong positions as a guess: the solve finds the nominal shape again.
    again = tr.Structure(**{**custom_args(robot), "initial_guess": x})
    np.testing.assert_allclose(lengths(again), lengths(robot), atol=1e-9)


def lengths(s: tr.Structure) -> np.ndarray:
    x = s.nominal_positions
    return np.linalg.norm(x[s.members[:, 0]] - x[s.members[:, 1]], axis=1)


def test_identity_is_exact_model_data_and_nominal_within_1e_9(robot: tr.Structure) -> None:
    stiffer = robot.stiffness.copy()
    stiffer[5] = np.nextafter(stiffer[5], np.inf)  # one ulp: another structure
    other = tr.Structure(**{**custom_args(robot), "stiffness": stiffer})
    assert other != robot and robot.difference(other) == "stiffness"
    assert other.digest != robot.digest
    fewer = robot.with_actuated(np.arange(30) < 12)
    assert robot.difference(fewer) == "actuated" and fewer != robot
    assert robot.difference(tr.prism(3)) == "num_nodes"
    assert robot != "six-bar" and {robot: 1}[tr.six_bar()] == 1
    # The preset rebuilt from its arrays and guess solves to the same structure.
    assert tr.Structure(**custom_args(robot)) == robot


def test_a_pool_file_reads_back_the_same_structure(tmp_path) -> None:
    for s in (tr.six_bar(), tr.prism(5)):
        path = tr.generate_pool(s, 4, progress=False).write(tmp_path / f"{s.num_nodes}.parquet")
        back = tr.Pool.read(path).structure
        assert back == s and back.digest == s.digest
        np.testing.assert_array_equal(back.nominal_positions, s.nominal_positions)
    with pytest.raises(tr.TensegrityInputError, match=r"another structure .*\"stiffness\""):
        stiffer = s.stiffness.copy()
        stiffer[0] *= 1 + 1e-15
        tr.Pool.read(path, tr.Structure(**{**custom_args(s), "stiffness": stiffer}))


def test_flag_arrays_must_be_bool(robot: tr.Structure) -> None:
    # Used to convert anything to bool: "no" and 0.1 were True, arange(30) 29 actuated.
    strings = np.where(robot.is_rod, "yes", "no")
    with pytest.raises(tr.TensegrityInputError, match="is_rod: must be a bool array, got dtype"):
        tr.Structure.from_nominal(**{**stored_arrays(robot), "is_rod": strings})
    with pytest.raises(tr.TensegrityInputError, match="is_rod: must be a bool array"):
        tr.Structure(**{**custom_args(robot), "is_rod": robot.is_rod.astype(float)})
    for bad in (np.arange(30), np.full(30, 0.1), np.full(30, np.nan), ["yes"] * 30):
        with pytest.raises(tr.TensegrityInputError, match="actuated: must be a bool array"):
            robot.with_actuated(bad)
    assert int(robot.with_actuated([True] * 3 + [False] * 27).actuated.sum()) == 3


def test_structure_arguments_must_be_structures(robot: tr.Structure) -> None:
    # Used to be AttributeError: 'int' object has no attribute '_core'.
    with pytest.raises(
        tr.TensegrityInputError, match="other: must be a tensegrity_rs.Structure, got int"
    ):
        robot.difference(5)
    assert robot != 5 and not (robot == None)  # noqa: E711 (== still says NotImplemented)


def test_output_matrix_needs_a_sequence_of_indices(robot: tr.Structure) -> None:
    # Used to be TypeError: 'int' object is not iterable.
    with pytest.raises(tr.TensegrityInputError, match=r"nodes: must be a 1-D sequence.*shape \(\)"):
        robot.output_matrix(5)
    with pytest.raises(tr.TensegrityInputError, match="axes: must be a 1-D sequence"):
        robot.output_matrix([0], axes=2)
    with pytest.raises(tr.TensegrityInputError, match="nodes: is not an array"):
        robot.output_matrix([[0], [1, 2]])
    assert robot.output_matrix([]).shape == (0, 36)
    np.testing.assert_array_equal(
        robot.output_matrix(np.array([3, 7]), axes=(0, 2)).nonzero()[1], [9, 11, 21, 23]
    )
