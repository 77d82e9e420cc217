"""Structure files (JSON, docs/structure-file.md), the authors' MATLAB robot files, and the
``--structure`` spec (six-bar, prism:P, a path) of every command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.sparse

import tensegrity_rs as tr
from conftest import numpy_forces
from tensegrity_rs.structure import load_structure  # also tr.load_structure

ROBOTS = Path(__file__).parent / "data" / "robots"
THREE_PRISM_JSON = ROBOTS / "three_prism.json"
THREE_PRISM_MAT = ROBOTS / "data_robot_three_prism.mat"
# The authors' three-prism in their 1-based numbering (e_ML_GenerateThreePrizm_floatingbase.m).
AUTHORS_CABLES = [(1, 2), (1, 3), (2, 3), (1, 4), (2, 5), (3, 6), (4, 5), (4, 6), (5, 6)]
AUTHORS_RODS = [(1, 6), (2, 4), (3, 5)]
AUTHORS_GUESS = [(0.866, 0.5, 0), (-0.866, 0.5, 0), (0, -1, 0), (1, 0, 1),
                 (-0.5, -0.866, 1), (-0.5, 0.866, 1)]  # fmt: skip


def authors_mat(path: Path, cables, rods, rest: dict, stiffness: dict, guess) -> Path:
    """A robot file in the authors' layout: symmetric node-by-node matrices (1-based pairs
    in, 0-based matrices out) and nodes_position with one column per node."""
    n = len(guess)
    mats = {k: np.zeros((n, n)) for k in ("Cables", "Rods", "rest_lengths", "stiffness_coef")}
    for kind, pairs in (("Cables", cables), ("Rods", rods)):
        for i, j in pairs:
            for a, b in ((i - 1, j - 1), (j - 1, i - 1)):
                mats[kind][a, b] = 1
                mats["rest_lengths"][a, b] = rest[kind]
                mats["stiffness_coef"][a, b] = stiffness[kind]
    scipy.io.savemat(path, dict(mats, nodes_position=np.asarray(guess, float).T))
    return path


def three_prism_mat(path: Path) -> Path:
    return authors_mat(path, AUTHORS_CABLES, AUTHORS_RODS, {"Cables": 0.5, "Rods": 3.0},
                       {"Cables": 10.0, "Rods": 100.0}, AUTHORS_GUESS)  # fmt: skip


def test_the_committed_mat_file_is_the_authors_layout(tmp_path: Path) -> None:
    made = scipy.io.loadmat(three_prism_mat(tmp_path / "made.mat"))
    committed = scipy.io.loadmat(THREE_PRISM_MAT)
    for key in ("Cables", "Rods", "rest_lengths", "stiffness_coef", "nodes_position"):
        np.testing.assert_array_equal(committed[key], made[key], err_msg=key)


def test_three_prism_reads_alike_from_both_formats_as_the_authors_define_it() -> None:
    ours = tr.Structure.from_file(THREE_PRISM_JSON)
    theirs = tr.Structure.from_matlab(THREE_PRISM_MAT)
    assert ours == theirs
    np.testing.assert_array_equal(ours.nominal_positions, theirs.nominal_positions)
    # the order of their files: i ascending, then j > i; cables, then rods
    pairs = [(i - 1, j - 1) for i, j in sorted(AUTHORS_CABLES) + sorted(AUTHORS_RODS)]
    assert [tuple(m) for m in ours.members] == pairs
    assert ours.actuated.tolist() == [True] * 9 + [False] * 3
    np.testing.assert_array_equal(ours.rest_lengths, [0.5] * 9 + [3.0] * 3)
    np.testing.assert_array_equal(ours.stiffness, [10.0] * 9 + [100.0] * 3)
    # The solved nominal: no net force (an independent numpy computation), rods in
    # compression, every cable in tension, and a three-fold symmetric shape.
    x = ours.nominal_positions
    assert np.abs(numpy_forces(ours, x, ours.rest_lengths)).max() < 1e-8
    lengths = np.linalg.norm(x[ours.members[:, 0]] - x[ours.members[:, 1]], axis=1)
    assert (lengths[9:] < 3.0).all() and (lengths[:9] > 0.5).all()
    bottom, vertical, top = [0, 1, 3], [2, 4, 5], [6, 7, 8]
    for group in (lengths[bottom], lengths[vertical], lengths[top], lengths[9:]):
        assert np.ptp(group) < 1e-9


def test_the_authors_six_bar_loads_as_our_preset(tmp_path: Path, robot: tr.Structure) -> None:
    one_based = [(i + 1, j + 1) for i, j in robot.members]
    path = authors_mat(tmp_path / "data_robot_sixbar.mat", one_based[:24], one_based[24:],
                       {"Cables": 0.25, "Rods": 0.5}, {"Cables": 100.0, "Rods": 1000.0},
                       robot.nominal_positions)  # fmt: skip
    assert tr.Structure.from_matlab(path) == robot


@pytest.mark.parametrize("spec", ["six-bar", "prism:3", "prism:12", str(THREE_PRISM_JSON)])
def test_written_files_read_back_equal_bit_for_bit(tmp_path: Path, spec: str) -> None:
    s = load_structure(spec)
    path = s.write(tmp_path / "robot.json")
    back = tr.Structure.from_file(path)
    assert back == s and back.digest == s.digest
    np.testing.assert_array_equal(back.nominal_positions, s.nominal_positions)
    assert json.loads(path.read_text())["format"] == "tensegrity_rs.structure"
    with pytest.raises(tr.TensegrityInputError, match="exists"):
        s.write(path)
    s.write(path, overwrite=True)


def test_specs_name_presets_and_files() -> None:
    assert load_structure("six-bar") == tr.six_bar()
    assert load_structure("prism:5") == tr.prism(5)
    assert load_structure(THREE_PRISM_JSON) == load_structure(THREE_PRISM_MAT)
    for bad, match in [
        ("prism:two", "integer"),
        ("prism:2", "3 <= p"),
        ("prism-3", "not six-bar, prism:P or an existing structure file"),
        ("no/such.json", "not six-bar"),
    ]:
        with pytest.raises(tr.TensegrityInputError, match=match):
            load_structure(bad)


COLUMNS = ("members", "is_rod", "stiffness", "rest_lengths", "actuated")


def _edited(tmp_path: Path, **changes) -> Path:
    data = json.loads(THREE_PRISM_JSON.read_text())
    data.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        del data[key]
    path = tmp_path / "robot.json"
    path.write_text(json.dumps(data))
    return path


def test_bad_files_name_the_file_and_the_field(tmp_path: Path) -> None:
    data = json.loads(THREE_PRISM_JSON.read_text())
    members = data["members"]
    cases = [
        ({"members": members[:-1] + [[2, 6]]}, r"members: member 11 \(2, 6\) names a node"),
        ({"members": members[:-1] + [[2]]}, r"robot.json: members\[11\]: must be a pair"),
        ({"stiffness": data["stiffness"][:-1] + ["x"]}, r"robot.json: stiffness\[11\]: must be a"),
        ({"stiffness": data["stiffness"][:-1] + [-1]}, r"robot.json: stiffness: member 11 has"),
        ({"rest_lengths": data["rest_lengths"][:-1]}, r"robot.json: rest_lengths: has 11 values"),
        ({"actuated": [False] * 12}, r"robot.json: actuated: no member is actuated"),
        ({"initial_guess": data["initial_guess"][:-1] + [[1, 2]]}, r"initial_guess\[5\]: must"),
        ({"initial_guess": None}, r"robot.json: initial_guess: give exactly one"),
        ({"version": 3}, r"robot.json: version: must be 1 or 2"),
        ({"rod_radius": 0.01}, r"robot.json: rod_radius: needs version 2"),
        ({"version": 2, "rod_radius": -1}, r"robot.json: rod_radius: must be finite"),
        ({"version": 2, "actuator_limits": [0.6, 1]}, r"robot.json: actuator_limits: \(0.6, 1.0\)"),
        ({"stifness": 1}, r"robot.json: stifness: unknown field"),
        ({"format": None}, r"robot.json: format: must be \"tensegrity_rs.structure\""),
        # Without its rods the prism is a mechanism: no stable equilibrium near the guess.
        ({key: data[key][:9] for key in COLUMNS}, r"robot.json: rest_lengths: the nominal rest"),
    ]  # fmt: skip
    for change, match in cases:
        with pytest.raises(tr.TensegrityInputError, match=match):
            tr.Structure.from_file(_edited(tmp_path, **change))
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(tr.TensegrityInputError, match=r"bad.json: is not valid JSON \(key must"):
        tr.Structure.from_file(tmp_path / "bad.json")


def test_bad_mat_files_name_the_file_and_the_field(tmp_path: Path) -> None:
    good = scipy.io.loadmat(THREE_PRISM_MAT)
    keys = ("Cables", "Rods", "rest_lengths", "stiffness_coef", "nodes_position")
    both = good["Cables"].copy()
    both[0, 5] = both[5, 0] = 1  # (0, 5) is a rod too
    clash = good["rest_lengths"].copy()
    clash[1, 0] = 0.7
    cases = [
        ({"Rods": None}, r"x.mat: Rods: is missing"),
        ({"Cables": good["Cables"][:5, :5]}, r"x.mat: Rods: must be 5 x 5"),
        ({"nodes_position": good["nodes_position"][:2]}, r"nodes_position: must be 3 x 6 or 6 x 3"),
        ({"Cables": both}, r"x.mat: Rods: nodes \(0, 5\) are a cable and a rod"),
        ({"rest_lengths": clash}, r"x.mat: rest_lengths: \(0, 1\) and \(1, 0\) differ"),
        ({"stiffness_coef": -good["stiffness_coef"]}, r"x.mat: stiffness_coef: member 0 has"),
        ({"rest_lengths": np.triu(good["rest_lengths"]) * (good["Rods"] != 0)}, r"no value for"),
    ]  # fmt: skip
    for change, match in cases:
        data = {k: good[k] for k in keys}
        data.update(change)
        scipy.io.savemat(tmp_path / "x.mat", {k: v for k, v in data.items() if v is not None})
        with pytest.raises(tr.TensegrityInputError, match=match):
            tr.Structure.from_matlab(tmp_path / "x.mat")
    # MATLAB's sparse() matrices read as the dense ones
    sparse = {k: scipy.sparse.csc_matrix(good[k]) for k in keys[:4]}
    scipy.io.savemat(tmp_path / "sparse.mat", dict(sparse, nodes_position=good["nodes_position"]))
    assert tr.Structure.from_matlab(tmp_path / "sparse.mat") == load_structure(THREE_PRISM_MAT)
    os.mkfifo(tmp_path / "fifo.mat")  # refused, not read (a FIFO would block)
    with pytest.raises(tr.TensegrityInputError, match="not a regular file"):
        load_structure(tmp_path / "fifo.mat")
    (tmp_path / "y.mat").write_text("not a mat file")
    with pytest.raises(tr.TensegrityInputError, match="y.mat: cannot be read"):
        tr.Structure.from_matlab(tmp_path / "y.mat")


def test_tensegrity_gen_reads_structure_files(tmp_path: Path, gen: Path) -> None:
    """The Rust CLI reads the same file, and its pool is the Python API's pool."""
    out = tmp_path / "pool.parquet"
    args = ["pool", "--structure", str(THREE_PRISM_JSON), "--count", "40", "--quiet"]
    subprocess.run([str(gen), *args, str(out)], check=True)
    structure = tr.Structure.from_file(THREE_PRISM_JSON)
    pool = tr.Pool.read(out, structure)
    ours = tr.generate_pool(structure, 40, spread=0.05, progress=False)
    np.testing.assert_array_equal(pool.positions, ours.positions)
    argv = [str(gen), "pool", "--structure", "robot.mat", str(tmp_path / "b.parquet")]
    bad = subprocess.run(argv, capture_output=True, text=True)
    assert bad.returncode == 2 and "tensegrity structure robot.mat --write" in bad.stderr
    assert not (tmp_path / "b.parquet").exists()
    argv = [str(gen), "inverse", "--pool", str(out), "--structure", "six-bar"]
    other = subprocess.run([*argv, str(tmp_path / "inv.parquet")], capture_output=True, text=True)
    assert other.returncode == 2 and "structure" in other.stderr
    assert not (tmp_path / "inv.parquet").exists()


def test_cli_structure_command_summarises_and_converts(tmp_path: Path) -> None:
    out = tmp_path / "three.json"
    done = subprocess.run([sys.executable, "-m", "tensegrity_rs.cli", "structure",
                           str(THREE_PRISM_MAT), "--write", str(out)],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "nodes 6, rods 3, cables 9, actuated 9" in done.stdout
    assert tr.Structure.from_file(out) == tr.Structure.from_matlab(THREE_PRISM_MAT)


def test_generate_takes_a_structure_file_and_refuses_other_pools(tmp_path: Path, capsys) -> None:
    from tensegrity_rs.cli import main

    pool = tmp_path / "pool.parquet"
    base = ["generate", "pool", "--count", "30", "--quiet"]
    assert main([*base, "--structure", str(THREE_PRISM_MAT), str(pool)]) == 0
    assert tr.Pool.read(pool, tr.Structure.from_file(THREE_PRISM_JSON)).counts["usable"] > 0
    for kind in ("inverse", "openings"):
        out = tmp_path / f"{kind}.parquet"
        count = ["--count", "40"] if kind == "openings" else []
        argv = ["generate", kind, "--pool", str(pool), *count, "--quiet", str(out)]
        assert main([*argv[:-1], "--structure", "six-bar", str(out)]) == 2
        assert "structure" in capsys.readouterr().err and not out.exists()
        assert main([*argv[:-1], "--structure", str(THREE_PRISM_JSON), str(out)]) == 0
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    capsys.readouterr()
    assert main([*base, "--structure", str(bad), str(tmp_path / "p2.parquet")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.json: format" in err
    assert not (tmp_path / "p2.parquet").exists()
