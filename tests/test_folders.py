"""Dataset folders (shards + manifest) without Ray: the rows and metadata of the unsharded
job, and every way a folder can be incomplete or mixed refused by name."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import polars as pl
import pytest

import tensegrity_rs as tr
from tensegrity_rs.cli import main
from tensegrity_rs.datasets import MANIFEST, local_shards, scan, shard_file, write_folder


def without_shards(meta: dict) -> dict:
    return {k: v for k, v in meta.items() if k != "shards"}


def pool_folder(out: Path, count: int = 60, shards: int = 3, seed: int = 4) -> Path:
    s = tr.six_bar()
    parts = local_shards(tr.generate_pool, s, count, shards=shards, seed=seed)
    return write_folder(out, shards, parts, progress=False)


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return pool_folder(tmp_path_factory.mktemp("folders") / "pool")


def test_a_folder_reads_as_the_unsharded_pool_and_labels(folder: Path, tmp_path: Path) -> None:
    whole = tr.generate_pool(tr.six_bar(), 60, seed=4, progress=False)
    pool = tr.Pool.read(folder)
    assert pool.frame.equals(whole.frame)
    # Same metadata apart from the shard list: sampling range, counts, digest all the job's.
    assert without_shards(pool.metadata) == whole.metadata
    assert [s["shard"] for s in pool.metadata["shards"]] == ["0/3", "1/3", "2/3"]
    # The lazy scan reads the same rows in shard order.
    files = [pl.read_parquet(folder / shard_file(i, 3)) for i in range(3)]
    assert scan(folder).collect().equals(pl.concat(files))
    # Openings of both samplings: a folder of label shards is the unsharded labels file,
    # and since the folder pool has the unsharded digest, labels of either pool match.
    for kw in ({}, {"distribution": "authors", "clearance": 0.02}):
        one = tr.label_openings(whole, 40, seed=5, progress=False, **kw)
        parts = (
            (i, tr.label_openings(pool, 40, seed=5, shard=f"{i}/4", progress=False, **kw))
            for i in range(4)
        )
        out = write_folder(tmp_path / f"labels-{len(kw)}", 4, parts, progress=False)
        labels = tr.Openings.read(out, pool=whole)
        assert labels.frame.equals(one.frame)
        assert without_shards(labels.metadata) == one.metadata


def test_cli_shards_without_ray_write_the_same_folder(folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "cli"
    argv = ["generate", "pool", "--count", "60", "--seed", "4", "--shards", "3", "--quiet"]
    assert main([*argv, str(out)]) == 0
    for i in range(3):  # the same bytes as the API's shards
        name = shard_file(i, 3)
        assert (out / name).read_bytes() == (folder / name).read_bytes()
    assert main([*argv, str(out)]) == 2  # exists: --force replaces a dataset folder only
    assert main([*argv, "--force", str(out)]) == 0
    (tmp_path / "plain").mkdir()
    assert main([*argv, "--force", str(tmp_path / "plain")]) == 2


def broken(folder: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    return copy


def manifest(path: Path) -> dict:
    return json.loads((path / MANIFEST).read_text())


@pytest.mark.parametrize(
    "damage, match",
    [
        ("missing", "shard 1 (shard-00001-of-00003.parquet) is missing"),
        ("doubled", "is not the file the job wrote"),
        ("doubled-manifest", "lists shard(s) [0] twice and misses [1]"),
        ("foreign-file", "foreign shards"),
        ("foreign-job", "is a shard of another job"),
        ("no-manifest", "without manifest.json"),
        ("wrong-index", "the manifest lists it as '1/3'"),
    ],
)
def test_incomplete_or_mixed_folders_are_refused(folder, tmp_path, damage, match) -> None:
    bad = broken(folder, tmp_path)
    m = manifest(bad)
    if damage == "missing":
        (bad / shard_file(1, 3)).unlink()
    elif damage == "doubled":
        shutil.copy(bad / shard_file(0, 3), bad / shard_file(1, 3))
    elif damage == "doubled-manifest":
        m["shards"][1] = dict(m["shards"][0])
    elif damage == "foreign-file":
        tr.generate_pool(tr.six_bar(), 4, progress=False).write(bad / "extra.parquet")
    elif damage in ("foreign-job", "wrong-index"):
        # A shard of another job (other seed), or shard 0 in shard 1's place, with the
        # manifest's file digest forged to match: the shard's own metadata gives it away.
        seed, spec = (9, "1/3") if damage == "foreign-job" else (4, "0/3")
        other = tr.generate_pool(tr.six_bar(), 60, seed=seed, shard=spec, progress=False)
        other.write(bad / shard_file(1, 3), overwrite=True)
        from tensegrity_rs.datasets import _file_digest

        m["shards"][1]["sha256"] = _file_digest(bad / shard_file(1, 3))
    elif damage == "no-manifest":
        (bad / MANIFEST).unlink()
    if damage != "no-manifest":
        (bad / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(tr.TensegrityInputError, match=re.escape(match)):
        tr.Pool.read(bad)


def test_an_interrupted_job_leaves_no_folder(tmp_path: Path) -> None:
    s = tr.six_bar()

    def parts():
        yield 0, tr.generate_pool(s, 20, shard="0/2", progress=False)
        raise KeyboardInterrupt  # the job stops before shard 1

    with pytest.raises(KeyboardInterrupt):
        write_folder(tmp_path / "pool", 2, parts(), progress=False)
    assert list(tmp_path.iterdir()) == []  # neither the folder nor its temporary sibling
    with pytest.raises(tr.TensegrityInputError, match=r"without shard\(s\) \[1\] of 2"):
        write_folder(tmp_path / "pool", 2, iter([(0, next(parts())[1])]), progress=False)
    assert list(tmp_path.iterdir()) == []
    other = tr.generate_pool(s, 20, seed=1, shard="1/2", progress=False)
    with pytest.raises(tr.TensegrityInputError, match="another job"):
        mixed = [(0, tr.generate_pool(s, 20, shard="0/2", progress=False)), (1, other)]
        write_folder(tmp_path / "pool", 2, mixed, progress=False)
    assert list(tmp_path.iterdir()) == []


def _forge_digest(m: dict, bad: Path) -> None:
    m["shards"][0]["digest"] = "sha256:" + "0" * 64


def _outside(m: dict, bad: Path) -> None:
    # The shard moved out of the folder, the manifest pointing at it (SHA-256 still right).
    shutil.move(bad / shard_file(2, 3), bad.parent / "outside.parquet")
    m["shards"][2]["file"] = "../outside.parquet"


def _absolute(m: dict, bad: Path) -> None:
    m["shards"][2]["file"] = str((bad / shard_file(2, 3)).resolve())


def _tampered_job(m: dict, bad: Path) -> None:
    m["job"]["sampling"]["seed"] = 999  # job_id unchanged


def _rehashed_job(m: dict, bad: Path) -> None:
    # The job edited and its id recomputed: the shards' own metadata give it away.
    from tensegrity_rs.datasets import _job_id

    m["job"]["sampling"]["seed"] = 999
    m["job_id"] = _job_id(m["job"])


def _field(*keys, value):
    def damage(m: dict, bad: Path) -> None:
        target = m
        for k in keys[:-1]:
            target = target[k]
        target[keys[-1]] = value

    return damage


def _write(name: str, directory: bool = False):
    def damage(m: dict, bad: Path) -> None:
        if directory:
            (bad / name).mkdir(parents=True)
        else:
            (bad / name).parent.mkdir(parents=True, exist_ok=True)
            (bad / name).write_bytes((bad / shard_file(0, 3)).read_bytes())

    return damage


@pytest.mark.parametrize(
    "damage, match",
    [
        (_forge_digest, "the manifest's shard 0 digest is 'sha256:000"),
        (_field("kind", value="openings"), "manifest.json: kind is 'openings'"),
        (_field("version", value=7), "version is 7; this reader reads version 1"),
        (_field("version", value=True), "version is True"),
        (_field("format", value="other"), "has format 'other'"),
        (_field("shards", 1, "index", value=True), "shards[1].index is True, not an int"),
        (_field("shards", 0, "index", value="0"), "shards[0].index is '0', not an int"),
        (_field("shards", 0, "rows", value=1), "the manifest's shard 0 rows is 1"),
        (_field("shards", 1, "shard", value="0/3"), "shard 1 has shard '0/3', expected '1/3'"),
        (_outside, "shard 2 has file '../outside.parquet', expected 'shard-00002-of-00003"),
        (_absolute, "shard 2 has file '/"),
        (_tampered_job, "job does not hash to job_id"),
        (_rehashed_job, "is a shard of another job than the manifest's"),
        (_field("job", value=None), "job must be an object"),
        (_write("extra.PARQUET"), "(foreign shards): ['extra.PARQUET']"),
        (_write("sub/x.parquet"), "(foreign shards): ['sub']"),
        (_write("empty", directory=True), "(foreign shards): ['empty']"),
        (_write("notes.txt"), "(foreign shards): ['notes.txt']"),
    ],
)
def test_a_forged_or_foreign_manifest_is_refused(folder, tmp_path, damage, match) -> None:
    bad = broken(folder, tmp_path)
    tr.Pool.read(bad)  # the copy reads before the damage
    m = manifest(bad)
    damage(m, bad)
    (bad / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(tr.TensegrityInputError, match=re.escape(match)) as error:
        tr.Pool.read(bad)
    assert str(bad) in str(error.value)  # names the folder (or its shard file)
    if "manifest's shard" not in match and "another job" not in match:
        with pytest.raises(tr.TensegrityInputError, match=re.escape(match)):
            scan(bad)  # the lazy scan checks the same manifest


def test_labels_refuse_a_pool_folder(folder: Path) -> None:
    with pytest.raises(tr.TensegrityInputError, match=re.escape("kind is 'pool', expected one")):
        tr.Openings.read(folder)
