"""Datasets: Parquet schema and metadata, determinism, shards, CLI parity, label correctness
(brute force in numpy) and bad input."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import polars as pl
import pytest

import tensegrity_rs as tr
from tensegrity_rs import datasets
from tensegrity_rs.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
N_POOL, N_OPEN = 300, 200


@pytest.fixture(scope="module")
def structure() -> tr.Structure:
    return tr.six_bar()


@pytest.fixture(scope="module")
def pool(structure: tr.Structure) -> datasets.Pool:
    return tr.generate_pool(structure, N_POOL, seed=5, progress=False)


@pytest.fixture(scope="module")
def labels(pool: datasets.Pool) -> datasets.Openings:
    return tr.label_openings(pool, N_OPEN, seed=7, progress=False)


@pytest.fixture(scope="module")
def authors(pool: datasets.Pool) -> datasets.Openings:
    return tr.label_openings(pool, N_OPEN, seed=7, distribution="authors", progress=False)


def run_gen(gen: Path, *args: object) -> subprocess.CompletedProcess:
    return subprocess.run([str(gen), *map(str, args), "--quiet"], capture_output=True, text=True)


def leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def widths_along(positions: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """(K, N) width of every configuration along every direction, in numpy (eq. 9)."""
    proj = np.einsum("kd,nid->kni", directions, positions)
    return proj.max(axis=2) - proj.min(axis=2)


# Schema and metadata ----------------------------------------------------------------------


def test_pool_round_trip_keeps_schema_and_metadata(pool, structure, tmp_path):
    path = pool.write(tmp_path / "pool.parquet")
    back = tr.Pool.read(path, structure)
    assert back.frame.equals(pool.frame) and back.metadata == pool.metadata
    assert dict(pl.read_parquet(path).schema) == datasets._schema("pool", structure)
    assert pl.read_parquet_metadata(path)["tensegrity_rs"] == pool._text
    # Rebuilt from the file alone, the structure is the same one.
    alone = tr.Pool.read(path)
    np.testing.assert_array_equal(alone.structure.members, structure.members)
    np.testing.assert_allclose(
        alone.structure.nominal_positions, structure.nominal_positions, atol=1e-12
    )
    assert leftovers(tmp_path) == []


def test_metadata_records_the_provenance(pool, labels, structure):
    meta = pool.metadata
    assert meta["schema_version"] == 3 and meta["kind"] == "pool"
    assert meta["digest"].startswith("sha256:") and len(meta["digest"]) == 7 + 64
    assert meta["package"] == "tensegrity_rs" and meta["version"]
    s = meta["structure"]
    assert s["num_nodes"] == 12 and s["members"] == structure.members.tolist()
    assert s["is_rod"] == structure.is_rod.tolist()
    assert s["stiffness"] == structure.stiffness.tolist()
    assert s["rest_lengths"] == structure.rest_lengths.tolist()
    assert s["actuated"] == structure.actuated.tolist() and s["cable_law"] == "linear"
    assert meta["keep_slack"] is False
    np.testing.assert_allclose(s["nominal_positions"], structure.nominal_positions.ravel())
    assert meta["sampling"] | {"distribution": None} == {
        "distribution": None,
        "spread": 0.05,
        "seed": 5,
        "count": N_POOL,
        "shard": None,
        "start": 0,
        "stop": N_POOL,
    }
    assert meta["solver"]["tol"] == 1e-9 and meta["solver"]["max_iter"] == 100
    assert meta["solver"]["method"] == "lockstep"
    c = meta["counts"]
    assert c["samples"] == N_POOL == c["usable"] + c["excluded"]
    assert c["usable"] == int(pool.usable.sum())
    assert c["converged"] == int(pool.frame["converged"].sum())
    lm = labels.metadata
    assert lm["kind"] == "openings" and lm["pool"]["digest"] == meta["digest"]
    assert lm["digest"].startswith("sha256:") and lm["digest"] != meta["digest"]
    assert lm["labelling"] == {"criterion": "rest_lengths", "clearance": 0.0}
    assert lm["sampling"]["seed"] == 7 and lm["sampling"]["count"] == N_OPEN
    assert lm["counts"]["fitted"] + lm["counts"]["unfitted"] == N_OPEN
    assert lm["counts"]["fitted"] == int(labels.frame["fitted"].sum())


def test_pool_rows_are_equilibria_in_the_body_frame(pool, structure):
    rest, x = pool.rest_lengths, pool.positions
    ok = pool.usable
    assert ok.mean() > 0.9
    nominal = structure.rest_lengths
    act = structure.actuated_indices
    assert np.all(np.abs(rest[:, act] - nominal[act]) <= 0.05)
    np.testing.assert_array_equal(
        np.delete(rest, act, axis=1), np.delete(np.broadcast_to(nominal, rest.shape), act, axis=1)
    )
    for b in np.flatnonzero(ok)[:20]:
        assert np.abs(tr.forces(structure, x[b], rest[b])).max() < 1e-8
        np.testing.assert_allclose(x[b].mean(axis=0), 0.0, atol=1e-12)


# Determinism and shards -------------------------------------------------------------------


def test_thread_count_does_not_change_the_data(structure, pool, labels):
    one = tr.generate_pool(structure, N_POOL, seed=5, threads=1, progress=False)
    two = tr.generate_pool(structure, N_POOL, seed=5, threads=2, progress=False)
    assert one.frame.equals(two.frame) and one.frame.equals(pool.frame)
    assert one._text == two._text
    l1 = tr.label_openings(pool, N_OPEN, seed=7, threads=1, progress=False)
    l2 = tr.label_openings(pool, N_OPEN, seed=7, threads=2, progress=False)
    assert l1.frame.equals(l2.frame) and l1.frame.equals(labels.frame)
    other = tr.generate_pool(structure, N_POOL, seed=6, progress=False)
    assert not other.frame.equals(pool.frame)


def test_shards_together_equal_the_unsharded_run(structure, pool, labels):
    parts = [
        tr.generate_pool(structure, N_POOL, seed=5, shard=f"{i}/3", progress=False)
        for i in range(3)
    ]
    assert [p.metadata["sampling"]["shard"] for p in parts] == ["0/3", "1/3", "2/3"]
    assert pl.concat([p.frame for p in parts]).equals(pool.frame)
    shards = [
        tr.label_openings(pool, N_OPEN, seed=7, shard=f"{i}/2", progress=False) for i in range(2)
    ]
    assert pl.concat([s.frame for s in shards]).equals(labels.frame)


# The Rust CLI -----------------------------------------------------------------------------


AUTHORS_FLAGS = (
    *("--distribution", "authors", "--width-range", "0.3,0.8"),
    *("--max-draws", "5000", "--clearance", "0.05"),
)


def authors_with_options(pool: datasets.Pool, shard: str) -> datasets.Openings:
    """The Python API's labels for AUTHORS_FLAGS."""
    return tr.label_openings(
        pool,
        N_OPEN,
        seed=7,
        distribution="authors",
        width_range=(0.3, 0.8),
        max_draws=5000,
        clearance=0.05,
        shard=shard,
        progress=False,
    )


def test_rust_cli_writes_the_same_tables_as_the_python_api(gen, pool, labels, authors, tmp_path):
    out = tmp_path / "pool.parquet"
    r = run_gen(gen, "pool", "--structure", "six-bar", "--count", N_POOL, "--seed", 5, out)
    assert r.returncode == 0, r.stderr
    assert pl.read_parquet(out).equals(pool.frame)  # plain polars reads it
    assert pl.read_parquet_metadata(out)["tensegrity_rs"] == pool._text
    assert tr.Pool.read(out).frame.equals(pool.frame)
    # Labelling the Python-written pool with the CLI gives the Python labels.
    py_pool = pool.write(tmp_path / "py_pool.parquet")
    r = run_gen(
        gen, "openings", "--pool", py_pool, "--count", N_OPEN, "--seed", 7, tmp_path / "o.parquet"
    )
    assert r.returncode == 0, r.stderr
    assert pl.read_parquet(tmp_path / "o.parquet").equals(labels.frame)
    back = tr.Openings.read(tmp_path / "o.parquet", pool=pool)
    assert back._text == labels._text
    r = run_gen(
        gen,
        "openings",
        "--pool",
        out,
        "--count",
        N_OPEN,
        "--seed",
        7,
        "--criterion",
        "shape",
        "--clearance",
        0.05,
        "--shard",
        "1/2",
        tmp_path / "s.parquet",
    )
    assert r.returncode == 0, r.stderr
    shape = tr.label_openings(
        pool, N_OPEN, seed=7, criterion="shape", clearance=0.05, shard="1/2", progress=False
    )
    assert pl.read_parquet(tmp_path / "s.parquet").equals(shape.frame)
    assert tr.Openings.read(tmp_path / "s.parquet")._text == shape._text
    # The authors' distribution: defaults, then every option and a shard.
    job = ("openings", "--pool", py_pool, "--count", N_OPEN, "--seed", 7)
    r = run_gen(gen, *job, "--distribution", "authors", tmp_path / "a.parquet")
    assert r.returncode == 0, r.stderr
    assert pl.read_parquet(tmp_path / "a.parquet").equals(authors.frame)
    assert tr.Openings.read(tmp_path / "a.parquet")._text == authors._text
    a1_file = tmp_path / "a1.parquet"
    r = run_gen(gen, *job, "--shard", "1/2", *AUTHORS_FLAGS, a1_file)
    assert r.returncode == 0, r.stderr
    a1 = authors_with_options(pool, "1/2")
    assert pl.read_parquet(a1_file).equals(a1.frame)
    assert tr.Openings.read(a1_file)._text == a1._text
    for method in ("svd", "exact"):
        r = run_gen(gen, "inverse", "--pool", out, "--method", method, tmp_path / f"{method}.pq")
        assert r.returncode == 0, r.stderr
        inv = tr.inverse_openings(pool, method, progress=False)
        assert pl.read_parquet(tmp_path / f"{method}.pq").equals(inv.frame)
        assert tr.Openings.read(tmp_path / f"{method}.pq")._text == inv._text


def test_python_cli_mirrors_the_api(pool, labels, authors, tmp_path, capsys):
    out = tmp_path / "pool.parquet"
    assert (
        cli_main(["generate", "pool", "--count", str(N_POOL), "--seed", "5", "--quiet", str(out)])
        == 0
    )
    assert tr.Pool.read(out).frame.equals(pool.frame)
    args = ["generate", "openings", "--pool", str(out), "--count", str(N_OPEN), "--seed", "7"]
    assert cli_main([*args, "--quiet", str(tmp_path / "o.parquet")]) == 0
    back = tr.Openings.read(tmp_path / "o.parquet")
    assert back.frame.equals(labels.frame) and back._text == labels._text
    a = tmp_path / "a.parquet"
    assert cli_main([*args, "--distribution", "authors", "--quiet", str(a)]) == 0
    back = tr.Openings.read(a)
    assert back.frame.equals(authors.frame) and back._text == authors._text
    assert cli_main([*args, *AUTHORS_FLAGS, "--shard", "0/2", "--quiet", "--force", str(a)]) == 0
    a0 = authors_with_options(pool, "0/2")
    back = tr.Openings.read(a)
    assert back.frame.equals(a0.frame) and back._text == a0._text
    assert cli_main(["generate", "pool", "--shard", "3/2", str(tmp_path / "x.parquet")]) == 2
    assert "shard" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        cli_main(["generate", "openings", "--help"])
    assert e.value.code == 0 and "--width-range" in capsys.readouterr().out


# Labels are right -------------------------------------------------------------------------


@pytest.mark.parametrize(("criterion", "clearance"), [("rest_lengths", 0.0), ("shape", 0.1)])
def test_labels_are_the_best_fitting_usable_configuration(pool, structure, criterion, clearance):
    lab = tr.label_openings(
        pool, N_OPEN, seed=3, criterion=criterion, clearance=clearance, progress=False
    )
    f = lab.frame
    d, h = lab.directions, lab.widths
    x, ok = pool.positions, pool.usable
    w = widths_along(x, d)
    if criterion == "rest_lengths":
        u, u0 = pool.actuated_rest_lengths, structure.rest_lengths[structure.actuated_indices]
        cost = np.linalg.norm(u - u0, axis=1)
    else:
        cost = np.linalg.norm((x - structure.nominal_positions).reshape(len(x), -1), axis=1)
    limit = (1 - clearance) * h
    index = {int(s): i for i, s in enumerate(pool.sample_id)}
    eps = 1e-12
    for k in range(len(f)):
        fits = ok & (w[k] <= limit[k] - eps)
        if f["fitted"][k]:
            b = index[f["sample_id"][k]]
            assert ok[b] and w[k, b] <= limit[k] + eps
            assert abs(f["label_width"][k] - w[k, b]) < 1e-12
            assert not np.any(fits & (cost < cost[b]))
        else:
            assert f["sample_id"][k] is None and f["label_width"][k] is None
            assert not fits.any()
    if clearance == 0.0:  # every sampled width is reachable by the narrowest configuration
        assert f["fitted"].all()
    # Widths lie between the narrowest usable width and the nominal width along the normal.
    lo = np.where(ok, w, np.inf).min(axis=1)
    hi = widths_along(structure.nominal_positions[None], d)[:, 0]
    assert np.all(h >= np.minimum(lo, hi) - eps) and np.all(h <= np.maximum(lo, hi) + eps)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-15)


def test_authors_openings_are_all_fitted_in_range_and_deterministic(pool, authors):
    f, m = authors.frame, authors.metadata
    assert len(f) == N_OPEN == authors.counts["fitted"] and f["fitted"].all()
    assert authors.counts["unfitted"] == 0
    sampling = m["sampling"]
    assert sampling["distribution"] == "authors" and sampling["description"]
    assert sampling["width_range"] == [0.05, 1.05] and sampling["max_draws"] == 100 * N_OPEN
    assert sampling["candidate_start"] == 0
    assert sampling["drawn"] == sampling["candidate_stop"] >= N_OPEN
    assert {k: sampling[k] for k in ("seed", "count", "shard", "start", "stop")} == {
        "seed": 7,
        "count": N_OPEN,
        "shard": None,
        "start": 0,
        "stop": N_OPEN,
    }
    h = authors.widths
    assert np.all((h >= 0.05) & (h < 1.05))
    np.testing.assert_array_equal(f["label_width"].to_numpy() <= h, True)
    # Every kept opening fits some usable configuration.
    w = widths_along(pool.positions[pool.usable], authors.directions)
    assert np.all(w.min(axis=1) <= h)
    one = tr.label_openings(pool, N_OPEN, seed=7, distribution="authors", threads=1, progress=False)
    assert one.frame.equals(f) and one._text == authors._text
    shards = [
        tr.label_openings(
            pool, N_OPEN, seed=7, distribution="authors", shard=f"{i}/3", progress=False
        )
        for i in range(3)
    ]
    assert pl.concat([s.frame for s in shards]).equals(f)
    spans = [
        (s.metadata["sampling"]["candidate_start"], s.metadata["sampling"]["candidate_stop"])
        for s in shards
    ]
    assert spans[0][0] == 0 and spans[-1][1] == sampling["candidate_stop"]
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:]))
    assert sum(s.metadata["sampling"]["drawn"] for s in shards) == sampling["drawn"]
    tight = tr.label_openings(pool, N_OPEN, seed=7, progress=False)
    assert tight.metadata["sampling"]["distribution"] == "tight"
    assert "width_range" not in tight.metadata["sampling"]


def test_authors_openings_are_mostly_wider_than_nominal(structure):
    """With the authors' wide widths most kept openings pass the undeformed robot anyway."""
    pool = tr.generate_pool(structure, 1000, spread=0.05, progress=False)
    lab = tr.label_openings(pool, 2000, seed=0, distribution="authors", progress=False)
    nominal = widths_along(structure.nominal_positions[None], lab.directions)[:, 0]
    share = float(np.mean(lab.widths >= nominal))
    assert 0.75 < share < 0.95, share  # about 0.87 (seeds 0-2: 0.87-0.89)
    drawn = lab.metadata["sampling"]["drawn"]
    assert 1.3 < drawn / 2000 < 1.9, drawn  # about 1.57 candidates per kept opening


def test_inverse_openings_are_tight_and_exact_is_tightest(pool):
    svd = tr.inverse_openings(pool, "svd", progress=False)
    exact = tr.inverse_openings(pool, "exact", progress=False)
    rows = np.flatnonzero(pool.usable)
    assert len(svd) == len(rows) == len(exact)
    x = pool.positions[rows]
    for inv in (svd, exact):
        along = np.einsum("kd,kid->ki", inv.directions, x)
        np.testing.assert_allclose(along.max(1) - along.min(1), inv.widths, atol=1e-12)
    assert np.all(exact.widths <= svd.widths + 1e-12)
    # No sampled direction is narrower than the exact minimum.
    dirs = np.random.default_rng(0).normal(size=(500, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    assert np.all(widths_along(x, dirs).min(axis=0) >= exact.widths - 1e-12)


def test_training_arrays_are_the_labels(pool, labels, structure):
    a = tr.training_arrays(labels, pool)
    k = int(labels.frame["fitted"].sum())
    assert a["directions"].shape == (k, 3) and a["widths"].shape == (k,)
    assert a["rest_lengths"].shape == (k, 24) and a["positions"].shape == (k, 12, 3)
    proj = np.einsum("kd,kid->ki", a["directions"], a["positions"])
    label_width = labels.frame.filter(pl.col("fitted"))["label_width"].to_numpy()
    np.testing.assert_allclose(proj.max(1) - proj.min(1), label_width, atol=1e-12)
    assert np.all(label_width <= a["widths"])
    rows = np.searchsorted(pool.sample_id, a["sample_id"])
    np.testing.assert_array_equal(a["rest_lengths"], pool.actuated_rest_lengths[rows])
    inv = tr.training_arrays(tr.inverse_openings(pool, progress=False), pool)
    assert len(inv["widths"]) == pool.counts["usable"]


# Bad input --------------------------------------------------------------------------------


def raises(match: str):
    return pytest.raises(tr.TensegrityInputError, match=match)


def test_bad_generation_input_is_named(structure):
    with raises("count"):
        tr.generate_pool(structure, 0, progress=False)
    with raises("shard"):
        tr.generate_pool(structure, 10, shard="3/2", progress=False)
    with raises("spread"):
        tr.generate_pool(structure, 10, spread=float("nan"), progress=False)
    with raises("spread"):
        tr.generate_pool(structure, 10, spread=0.3, progress=False)
    with raises("tol"):
        tr.generate_pool(structure, 10, tol=float("inf"), progress=False)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        # Issue 10: OverflowError, PanicException or silent truncation before.
        (dict(seed=-1), r"seed: must be an integer in \[0, 18446744073709551615\], got -1"),
        (dict(seed=2**64), r"seed: .*\[0, 18446744073709551615\]"),
        (dict(seed=1.5), "seed: .* got 1.5"),
        (dict(seed=np.float64(3.0)), "seed"),
        (dict(count=True), r"count: must be an integer in \[1, "),
        (dict(count=-5), "count"),
        (dict(count=2**64), "count"),
        (dict(count=8.0), "count"),
        (dict(max_iter=-1), r"max_iter: must be"),
        (dict(max_iter=2**32), r"max_iter: must be"),
        (dict(threads=10**6), r"threads: must be between 1 and 1024, got 1000000"),
        (dict(threads=-1), "threads"),
        (dict(threads=1.5), "threads"),
    ],
)
def test_integer_arguments_follow_one_rule(structure, pool, kwargs, message):
    args = {"count": 4, "progress": False, **kwargs}
    with raises(message):
        tr.generate_pool(structure, **args)
    if "max_iter" not in kwargs:
        with raises(message):
            tr.label_openings(pool, **args)
    if "threads" in kwargs:
        with raises(message):
            tr.inverse_openings(pool, threads=kwargs["threads"], progress=False)


def test_numpy_integers_are_accepted(structure, pool):
    a = tr.generate_pool(structure, np.int32(6), seed=np.uint64(5), threads=np.int8(2),
                         max_iter=np.int64(100), progress=False)  # fmt: skip
    b = tr.generate_pool(structure, 6, seed=5, progress=False)
    assert a.frame.equals(b.frame) and a.metadata == b.metadata
    labels = tr.label_openings(pool, np.uint16(5), seed=np.int64(7), max_draws=np.int64(10**5),
                               distribution="authors", progress=False)  # fmt: skip
    assert labels.counts["fitted"] == 5
    with raises("max_draws"):
        tr.label_openings(pool, 5, max_draws=0.5, distribution="authors", progress=False)
    with raises("directions.*complex"):
        tr.label_openings(pool, directions=[[1j, 0, 0]], widths=[0.4], progress=False)


def test_bad_labelling_input_is_named(pool):
    one = np.array([[1.0, 0.0, 0.0]])
    with raises("widths"):
        tr.label_openings(pool, directions=one, widths=[0.0], progress=False)
    with raises("widths"):
        tr.label_openings(pool, directions=one, widths=[-0.4], progress=False)
    with raises("widths"):
        tr.label_openings(pool, directions=one, widths=[np.nan], progress=False)
    with raises("directions"):
        tr.label_openings(pool, directions=[[np.inf, 0, 0]], widths=[0.5], progress=False)
    with raises("directions"):
        tr.label_openings(pool, directions=[[0.0, 0, 0]], widths=[0.5], progress=False)
    with raises("widths"):
        tr.label_openings(pool, directions=np.ones((2, 3)), widths=[0.5] * 3, progress=False)
    with raises("widths"):
        tr.label_openings(pool, directions=np.ones((2, 2)), widths=[0.5] * 2, progress=False)
    with raises("directions"):
        tr.label_openings(pool, directions=np.ones((0, 3)), widths=[], progress=False)
    with raises("criterion"):
        tr.label_openings(pool, 10, criterion="volume", progress=False)
    with raises("clearance"):
        tr.label_openings(pool, 10, clearance=float("inf"), progress=False)
    with raises("shard"):
        tr.label_openings(pool, 10, shard="3/2", progress=False)
    with raises("method"):
        tr.inverse_openings(pool, "pca", progress=False)
    for bad in [(0.5, 0.5), (0.6, 0.5), (-0.1, 1.0), (np.nan, 1.0), (0.1, np.inf), (0.1,), "ab"]:
        with raises("^width_range"):
            tr.label_openings(pool, 10, distribution="authors", width_range=bad, progress=False)
    with raises("^distribution.*one of tight, authors"):
        tr.label_openings(pool, 10, distribution="uniform", progress=False)  # type: ignore[arg-type]
    with raises("^width_range.*authors"):
        tr.label_openings(pool, 10, width_range=(0.1, 1.0), progress=False)
    with raises("^max_draws"):
        tr.label_openings(pool, 10, distribution="authors", max_draws=5, progress=False)
    with raises("^max_draws"):
        tr.label_openings(pool, 10, distribution="authors", max_draws=-1, progress=False)
    with raises(r"^count: only 0 of the 10000 openings drawn so far fit the pool.*width_range"):
        tr.label_openings(
            pool, 10, distribution="authors", width_range=(0.01, 0.02), progress=False
        )
    with raises(r"^count: only \d+ of the 100 openings.*max_draws"):
        tr.label_openings(pool, 90, distribution="authors", max_draws=100, progress=False)
    with raises("^distribution"):
        tr.label_openings(
            pool, directions=one, widths=[0.6], distribution="authors", progress=False
        )
    with raises("^width_range"):
        tr.label_openings(pool, directions=one, widths=[0.6], width_range=(0.1, 1), progress=False)
    dead = datasets.Pool(pool.frame.with_columns(stable=pl.lit(False)), pool._text, pool.structure)
    with raises("no usable"):
        tr.label_openings(dead, 10, progress=False)
    with raises("no usable"):
        tr.inverse_openings(dead, progress=False)
    given = tr.label_openings(pool, directions=one * 3.0, widths=[0.6], progress=False)
    assert given.directions.tolist() == one.tolist()
    assert given.metadata["sampling"] == {
        "distribution": "given",
        "description": "given by the caller",
        "count": 1,
    }


# The Rust jobs ----------------------------------------------------------------------------


def test_jobs_seal_their_metadata_in_rust_without_a_round_trip(pool, labels, monkeypatch):
    """Issue 10: the pool's columns went Rust -> Python -> Rust for their digest; the jobs
    now seal the metadata from the table they made, and it matches the frame."""

    def refused(*args: object) -> str:
        raise AssertionError("a job's columns came back to Rust for their digest")

    monkeypatch.setattr(datasets._core, "seal_metadata", refused)
    fresh = tr.generate_pool(pool.structure, N_POOL, seed=5, progress=False)
    again = tr.label_openings(fresh, N_OPEN, seed=7, progress=False)
    inv = tr.inverse_openings(fresh, progress=False)
    monkeypatch.undo()
    assert fresh._text == pool._text and again._text == labels._text
    for made in (fresh, again, inv):  # the digest the job sealed is the frame's own
        assert made._sealed(made.frame)[1] == made._text


def test_jobs_report_progress_and_stop_on_an_exception(structure, pool):
    seen: list[tuple[int, int]] = []
    made = tr._core.pool_job(
        structure._core, 5000, 0.05, 1, "1/2", 1e-9, 100, 2, False, lambda *a: seen.append(a)
    )
    assert seen == [(2048, 2500), (2500, 2500)] and len(made[0]["sample_id"]) == 2500

    class Stop(Exception):
        pass

    calls = []

    def stop(done: int, total: int) -> None:
        calls.append(done)
        raise Stop

    with pytest.raises(Stop):
        tr._core.pool_job(structure._core, 5000, 0.05, 1, None, 1e-9, 100, 2, False, stop)
    assert calls == [2048], "a stopped job runs no further chunk"
    columns, valid = datasets._columns("pool", pool.frame, structure)
    with pytest.raises(Stop):
        tr._core.inverse_job(structure._core, columns, valid, pool._text, "svd", 1, stop)


def test_given_openings_have_no_shards(pool):
    with raises("^shard: does not apply to given openings"):
        tr.label_openings(pool, directions=[[0, 0, 1.0]], widths=[0.5], shard="0/2", progress=False)
    with raises("^directions: directions and widths must be given together"):
        tr.label_openings(pool, directions=[[0, 0, 1.0]], progress=False)


def test_files_are_never_half_written_or_overwritten(pool, tmp_path):
    with raises("does not exist"):
        pool.write(tmp_path / "missing" / "pool.parquet")
    (tmp_path / "folder").mkdir()
    with raises("folder is a directory"):  # used to be a raw IsADirectoryError
        pool.write(tmp_path / "folder", overwrite=True)
    assert not (tmp_path / "missing").exists()
    path = pool.write(tmp_path / "pool.parquet")
    before = path.read_bytes()
    with raises("exists"):
        pool.write(path)
    assert path.read_bytes() == before
    pool.write(path, overwrite=True)
    assert leftovers(tmp_path) == []


def AUTHORS_BAD_INPUT(pool_file: Path) -> list[tuple]:  # noqa: N802
    """Bad --distribution authors input for both CLIs; the last item keys AUTHORS_ERRORS."""
    base = ("openings", "--pool", pool_file, "--count", 10, "--distribution")
    return [
        (*base, "authors", "--width-range=0.5,0.5"),
        (*base, "authors", "--width-range=-0.1,1"),
        (*base, "authors", "--width-range=nan,1"),
        (*base, "authors", "--width-range=0.5"),
        (*base, "authors", "--width-range=0.01,0.02"),
        (*base, "uniform"),
        (*base, "tight", "--width-range=0.1,1"),
    ]


AUTHORS_ERRORS = {
    "--width-range=0.5,0.5": "width_range: must be finite",
    "--width-range=-0.1,1": "width_range: must be finite",
    "--width-range=nan,1": "width_range: must be finite",
    "--width-range=0.5": "width_range: expected LO,HI",
    "--width-range=0.01,0.02": "count: only 0 of the 10000 openings drawn so far fit the pool",
    "uniform": "distribution: must be one of tight, authors",
    "--width-range=0.1,1": "width_range: only applies to distribution 'authors'",
}


def test_python_cli_bad_authors_input_exits_2_without_a_file(tmp_path, capsys):
    pool_file = tmp_path / "p.parquet"
    assert cli_main(["generate", "pool", "--count", "20", "--quiet", str(pool_file)]) == 0
    for case in AUTHORS_BAD_INPUT(pool_file):
        out = tmp_path / "out.parquet"
        capsys.readouterr()
        assert cli_main(["generate", *map(str, case), "--quiet", str(out)]) == 2, case
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and AUTHORS_ERRORS[case[-1]] in err, err
        assert not out.exists() and leftovers(tmp_path) == [], case


def test_cli_bad_input_exits_2_without_a_file(gen, tmp_path):
    pool_file = tmp_path / "p.parquet"
    assert run_gen(gen, "pool", "--count", 20, pool_file).returncode == 0
    cases = [
        ("pool", "--count", 10, "--shard", "3/2"),
        ("pool", "--count", 0),
        ("pool", "--count", 10, "--spread", "nan"),
        ("pool", "--structure", "seven-bar"),
        ("openings", "--pool", pool_file, "--criterion", "volume"),
        ("openings", "--pool", pool_file, "--clearance", "inf"),
        ("openings", "--pool", tmp_path / "none.parquet"),
        ("inverse", "--pool", pool_file, "--method", "pca"),
        ("pool", "--count", 10, "--threads", 10**6),
        ("pool", "--count", 10, "--max-iter", 2**32),
        ("pool", "--count", 10, "--structure", "prism:511"),
        *AUTHORS_BAD_INPUT(pool_file),
    ]
    for case in cases:
        out = tmp_path / "out.parquet"
        r = run_gen(gen, *case, out)
        assert r.returncode == 2 and "error" in r.stderr, case
        assert not out.exists() and leftovers(tmp_path) == [], case
        if "--distribution" in case:  # one line naming the argument
            assert r.stderr.count("\n") == 1 and AUTHORS_ERRORS[case[-1]] in r.stderr, r.stderr
    r = run_gen(gen, "pool", "--count", 10, tmp_path / "missing" / "p.parquet")
    assert r.returncode == 2 and "does not exist" in r.stderr
    r = run_gen(gen, "pool", "--count", 10, "--force", tmp_path)
    assert r.returncode == 2 and r.stderr.strip().endswith("is a directory"), r.stderr
    before = pool_file.read_bytes()
    r = run_gen(gen, "pool", "--count", 10, pool_file)
    assert r.returncode == 2 and "--force" in r.stderr and pool_file.read_bytes() == before


def rewrite(src: Path, dst: Path, edit_meta=None, edit_frame=None) -> Path:
    frame = pl.read_parquet(src)
    text = pl.read_parquet_metadata(src)["tensegrity_rs"]
    meta = json.loads(text)
    if edit_meta:
        edit_meta(meta)
        text = json.dumps(meta)
    if edit_frame:
        frame = edit_frame(frame)
    frame.write_parquet(dst, compression="snappy", metadata={"tensegrity_rs": text})
    return dst


def test_reading_rejects_mismatched_or_damaged_files(pool, labels, structure, tmp_path):
    path = pool.write(tmp_path / "pool.parquet")
    v4 = rewrite(path, tmp_path / "v4.parquet", edit_meta=lambda m: m.update(schema_version=4))
    with raises(r"v4\.parquet.*schema_version 4, this version of tensegrity_rs reads \[1, 2, 3\]"):
        tr.Pool.read(v4)
    other = structure.with_actuated(np.arange(30) < 12)
    with raises(r"pool\.parquet.*another structure.*actuated"):
        tr.Pool.read(path, other)
    with raises(r"pool\.parquet.*another structure"):
        tr.Pool.read(path, tr.prism(3))
    edited = rewrite(
        path,
        tmp_path / "edited.parquet",
        edit_frame=lambda f: f.with_columns(energy=pl.col("energy") * 2),
    )
    with raises(r"edited\.parquet.*digest"):
        tr.Pool.read(edited)
    cut = tmp_path / "cut.parquet"
    cut.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with raises(r"cut\.parquet"):
        tr.Pool.read(cut)
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"not parquet at all" * 100)
    with raises(r"junk\.parquet"):
        tr.Pool.read(junk)
    plain = tmp_path / "plain.parquet"
    pl.DataFrame({"a": [1]}).write_parquet(plain)
    with raises(r"plain\.parquet.*metadata"):
        tr.Pool.read(plain)
    with raises("does not exist"):
        tr.Pool.read(tmp_path / "none.parquet")
    lab = labels.write(tmp_path / "labels.parquet")
    with raises(r"labels\.parquet.*expected a \"pool\""):
        tr.Pool.read(lab)
    with raises(r"pool\.parquet.*expected a \"openings\""):
        tr.Openings.read(path)
    renamed = rewrite(
        lab, tmp_path / "renamed.parquet", edit_frame=lambda f: f.rename({"width": "gap"})
    )
    with raises(r"renamed\.parquet: has no column \"width\".*extra column \"gap\""):
        tr.Openings.read(renamed)
    another = tr.generate_pool(structure, 20, seed=99, progress=False)
    with raises("pool"):
        tr.Openings.read(lab, pool=another)
    with raises("pool"):
        tr.training_arrays(labels, another)


# Files: digests, exclusive writes, temporary files, edited frames, counts, odd files ----------

V1 = ROOT / "tests" / "data" / "v1"
"""Schema version 1 files written by the version 1 ``tensegrity-gen`` (pool --count 12
--seed 3; openings --count 10 --seed 4; inverse), to check that they still read."""


def flipped_reads(obj, cls, path: Path, flips: int = 300) -> dict[str, int]:
    """Reads ``path`` with one bit flipped at ``flips`` places spread over the file: how
    many reads were refused and how many gave the written frame ('changed' must stay 0)."""
    data = path.read_bytes()
    out = {"refused": 0, "same": 0, "changed": 0}
    for pos in range(0, len(data), max(1, len(data) // flips)):
        b = bytearray(data)
        b[pos] ^= 1 << (pos % 8)
        q = path.with_name("flipped.parquet")
        q.write_bytes(bytes(b))
        try:
            back = cls.read(q)
        except tr.TensegrityInputError:
            out["refused"] += 1
            continue
        out["same" if back.frame.equals(obj.frame) else "changed"] += 1
    return out


def test_no_single_bit_flip_reads_as_other_values(pool, structure, tmp_path):
    """Version 1 openings files had no digest: most bit flips in their data read silently."""
    small = tr.generate_pool(structure, 30, seed=1, progress=False)
    cases = [
        (small, tr.Pool, "pool"),
        (tr.label_openings(small, 20, seed=2, clearance=0.2, progress=False), tr.Openings, "o"),
        (tr.inverse_openings(small, progress=False), tr.Openings, "inverse"),
    ]
    for obj, cls, name in cases:
        assert obj.metadata["digest"].startswith("sha256:")
        counts = flipped_reads(obj, cls, obj.write(tmp_path / f"{name}.parquet"))
        assert counts["changed"] == 0 and counts["refused"] > counts["same"] / 2, (name, counts)


def test_digests_name_the_file_in_both_readers(gen, pool, labels, tmp_path):
    path = pool.write(tmp_path / "pool.parquet")
    edited = rewrite(
        path,
        tmp_path / "edited.parquet",
        edit_frame=lambda f: f.with_columns(residual=pl.col("residual") * (1 + 2**-52)),
    )
    with raises(r"edited\.parquet: content does not match its digest sha256:"):
        tr.Pool.read(edited)
    r = run_gen(gen, "openings", "--pool", edited, "--count", 5, tmp_path / "o.parquet")
    assert r.returncode == 2 and "edited.parquet: content does not match its digest" in r.stderr
    lab = labels.write(tmp_path / "labels.parquet")
    moved = rewrite(
        lab,
        tmp_path / "moved.parquet",
        edit_frame=lambda f: f.with_columns(width=pl.col("width") * (1 + 1e-15)),
    )
    with raises(r"moved\.parquet: content does not match its digest"):
        tr.Openings.read(moved)
    # Labels still name their pool by its (SHA-256) digest.
    assert (
        tr.Openings.read(lab, pool=tr.Pool.read(path)).metadata["pool"]["digest"]
        == (pool.metadata["digest"])
    )


def test_version_1_files_still_read(gen, tmp_path):
    pool = tr.Pool.read(V1 / "pool.parquet")
    assert pool.metadata["schema_version"] == 1 and pool.metadata["digest"].startswith("fnv1a64:")
    labels = tr.Openings.read(V1 / "openings.parquet", pool=pool)
    assert labels.counts["openings"] == len(labels) == 10
    assert len(tr.Openings.read(V1 / "inverse.parquet", pool=pool)) == pool.counts["usable"]
    # The version 1 pool digest (FNV-1a) is still checked, by both readers.
    edited = rewrite(
        V1 / "pool.parquet",
        tmp_path / "edited.parquet",
        edit_frame=lambda f: f.with_columns(energy=pl.col("energy") * 2),
    )
    with raises(r"edited\.parquet: content does not match its digest fnv1a64:"):
        tr.Pool.read(edited)
    r = run_gen(gen, "openings", "--pool", edited, "--count", 5, tmp_path / "o.parquet")
    assert r.returncode == 2 and "digest" in r.stderr
    r = run_gen(
        gen, "openings", "--pool", V1 / "pool.parquet", "--count", 5, tmp_path / "o.parquet"
    )
    assert r.returncode == 0, r.stderr
    # Written again, a version 1 pool is a version 3 file.
    again = tr.Pool.read(pool.write(tmp_path / "again.parquet"))
    assert again.metadata["schema_version"] == 3 and again.frame.equals(pool.frame)


def test_of_two_writers_to_one_path_only_one_succeeds(gen, pool, tmp_path, monkeypatch):
    path = tmp_path / "pool.parquet"
    # Both writers pass the early check before either writes: the second still fails.
    monkeypatch.setattr(datasets, "_check_destination", lambda path, overwrite: None)
    pool.write(path)
    before = path.read_bytes()
    other = tr.generate_pool(pool.structure, 5, seed=1, progress=False)
    with raises(r"pool\.parquet exists; pass --force"):
        other.write(path)
    assert path.read_bytes() == before and leftovers(tmp_path) == []
    other.write(path, overwrite=True)
    assert len(tr.Pool.read(path)) == 5
    # Concurrent CLI writers: exactly one wins, the others say the file exists.
    out = tmp_path / "cli.parquet"
    job = [str(gen), "pool", "--count", "3000", "--threads", "1", "--quiet", str(out)]
    procs = [subprocess.Popen(job, stderr=subprocess.PIPE, text=True) for _ in range(4)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    assert sorted(rc for rc, _ in results) == [0, 2, 2, 2], results
    assert all("exists" in err for rc, err in results if rc), results
    assert len(tr.Pool.read(out)) == 3000 and leftovers(tmp_path) == []


def test_temporary_files_are_short_named_and_ignored(gen, pool, tmp_path):
    long = "p" * 240 + ".parquet"  # 248 bytes: '.NAME.PID.tmp' would pass the 255 limit
    assert len(tr.Pool.read(pool.write(tmp_path / long))) == len(pool)
    r = run_gen(gen, "pool", "--count", 10, tmp_path / ("c" * 240 + ".parquet"))
    assert r.returncode == 0, r.stderr
    assert leftovers(tmp_path) == []
    # What a killed writer leaves behind does not disturb the next writers and readers.
    stale = tmp_path / ".tensegrity-999999-0123456789abcdef.tmp"
    stale.write_bytes(b"half a parquet file")
    pool.write(tmp_path / long, overwrite=True)
    r = run_gen(gen, "inverse", "--pool", tmp_path / long, tmp_path / "inverse.parquet")
    assert r.returncode == 0, r.stderr
    assert leftovers(tmp_path) == [stale.name]


def test_edited_frames_write_files_that_read_back(gen, pool, labels, tmp_path):
    edited = tr.Pool(pool.frame, pool._text, pool.structure)
    edited.frame = edited.frame.with_columns(energy=pl.col("energy") * 2).slice(10, 50)
    assert edited.counts["samples"] == 50 and edited.metadata["digest"] != pool.metadata["digest"]
    back = tr.Pool.read(edited.write(tmp_path / "edited.parquet"))
    assert back.frame.equals(edited.frame) and back.metadata == edited.metadata
    # An in-place edit is seen when writing, too.
    edited.frame[0, "energy"] = 123.0
    assert tr.Pool.read(edited.write(tmp_path / "in_place.parquet")).frame["energy"][0] == 123.0
    # Labels made from the edited pool name it, and the CLI reads it.
    lab = tr.label_openings(edited, 20, seed=1, progress=False)
    assert lab.metadata["pool"]["digest"] == edited.metadata["digest"]
    r = run_gen(gen, "openings", "--pool", tmp_path / "edited.parquet", "--count", 20, "--seed", 1,
                tmp_path / "o.parquet")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert tr.Openings.read(tmp_path / "o.parquet", pool=back).frame.equals(lab.frame)
    head = tr.Openings(labels.frame.head(7), labels._text, labels.structure)
    assert tr.Openings.read(head.write(tmp_path / "head.parquet")).counts["openings"] == 7
    # Frames that no file may hold are refused when set, with what is wrong.
    with raises(r"^frame: has an extra column \"extra\""):
        edited.frame = edited.frame.with_columns(extra=pl.lit(1))
    with raises(r"^frame: column \"iterations\" is Int32, expected UInt32"):
        edited.frame = edited.frame.with_columns(iterations=pl.lit(3))
    with raises(r"^frame: column \"converged\" has 1 null value"):
        edited.frame = edited.frame.with_columns(
            converged=pl.when(pl.int_range(pl.len()) == 0).then(None).otherwise("converged")
        )
    with raises(r"^frame: row 0: fitted is false but sample_id is set"):
        head.frame = head.frame.with_columns(fitted=pl.lit(False))
    assert len(edited) == 50 and len(head) == 7  # unchanged by the refused frames


def test_counts_are_checked_against_the_rows(gen, pool, labels, tmp_path):
    path = pool.write(tmp_path / "pool.parquet")

    def bump(key):
        return lambda m: m["counts"].update({key: m["counts"][key] + 1})

    for key in ("samples", "usable", "converged", "stable"):
        bad = rewrite(path, tmp_path / f"{key}.parquet", edit_meta=bump(key))
        want = rf"{key}\.parquet: counts\.{key} is \d+ in the metadata but the rows have \d+"
        with raises(want):
            tr.Pool.read(bad)
        r = run_gen(gen, "inverse", "--pool", bad, tmp_path / "inverse.parquet")
        assert r.returncode == 2 and f"counts.{key} is" in r.stderr, r.stderr
    lab = labels.write(tmp_path / "labels.parquet")
    for key in ("openings", "fitted"):
        bad = rewrite(lab, tmp_path / f"{key}.parquet", edit_meta=bump(key))
        with raises(rf"counts\.{key} is \d+ in the metadata"):
            tr.Openings.read(bad)


def test_both_readers_refuse_extra_columns_and_nulls(gen, pool, tmp_path):
    path = pool.write(tmp_path / "pool.parquet")
    first_null = pl.when(pl.int_range(pl.len()) == 0).then(None)
    cases = {
        "extra": (
            lambda f: f.with_columns(extra=pl.lit(1.0)),
            'has an extra column "extra" (not in the pool schema)',
        ),
        "converged": (
            lambda f: f.with_columns(converged=first_null.otherwise("converged")),
            'column "converged" has 1 null value(s) (it is not nullable)',
        ),
        "positions": (
            lambda f: f.with_columns(positions=first_null.otherwise("positions")),
            'column "positions" has 1 null value(s)',
        ),
        "missing": (lambda f: f.drop("energy"), 'has no column "energy" (Float64)'),
    }
    for name, (edit, message) in cases.items():
        bad = rewrite(path, tmp_path / f"{name}.parquet", edit_frame=edit)
        with pytest.raises(tr.TensegrityInputError) as e:
            tr.Pool.read(bad)
        assert f"{name}.parquet: {message}" in str(e.value), str(e.value)
        r = run_gen(gen, "openings", "--pool", bad, "--count", 5, tmp_path / "o.parquet")
        assert r.returncode == 2 and f"{name}.parquet: {message}" in r.stderr, r.stderr


def test_readers_open_only_regular_files(gen, tmp_path):
    fifo = tmp_path / "fifo.parquet"
    os.mkfifo(fifo)
    for path in (fifo, tmp_path):
        with raises("is not a regular file"):
            tr.Pool.read(path)
        with raises("is not a regular file"):
            tr.Openings.read(path)
        for cmd in ("openings", "inverse"):
            r = subprocess.run(
                [str(gen), cmd, "--pool", str(path), "--quiet", str(tmp_path / "o.parquet")],
                capture_output=True,
                text=True,
                timeout=60,  # a FIFO used to block here for ever
            )
            assert r.returncode == 2 and "is not a regular file" in r.stderr, r.stderr


def test_frames_with_values_no_dataset_holds_are_refused(pool, labels):
    """Values the dtypes cannot rule out: repeated ids, shapes that are not equilibria,
    openings that are not openings (labels join on ids, training trusts the rest)."""
    edited = tr.Pool(pool.frame, pool._text, pool.structure)
    with raises(r"^frame: row 1: sample_id 5 repeats an earlier row"):
        edited.frame = edited.frame.with_columns(sample_id=pl.lit(5, pl.UInt64))
    with raises(r"^frame: row 0: is usable but not an equilibrium"):
        edited.frame = edited.frame.with_columns(positions=pl.col("positions") * 1.1)
    with raises(r"^frame: row 0: rest_lengths must be finite and >= 0"):
        edited.frame = edited.frame.with_columns(rest_lengths=pl.col("rest_lengths") * -1)
    head = tr.Openings(labels.frame.head(7), labels._text, labels.structure)
    with raises(r"^frame: row \d+: label_width must be"):
        head.frame = head.frame.with_columns(width=pl.col("width") * 0.1)
    with raises(r"^frame: row 0: width must be finite and > 0"):
        head.frame = head.frame.with_columns(width=pl.col("width") * -1)
    with raises(r"^frame: row 0: direction is not a unit vector"):
        head.frame = head.frame.with_columns(direction=pl.col("direction") * 0)
