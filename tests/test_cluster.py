"""Ray execution on a local Ray instance the module starts and stops itself (2 CPUs, no
dashboard): dataset folders and the training grid equal the single-process results, a
killed worker is retried, a grid resumes, bad input is refused. Skipped, with the reason,
only where Ray is not installed."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import polars as pl
import pytest

import tensegrity_rs as tr
from tensegrity_rs import cluster
from tensegrity_rs.cli import main
from tensegrity_rs.datasets import shard_file

ROOT = Path(__file__).resolve().parent.parent


def test_importing_the_package_does_not_import_ray() -> None:
    modules = "tensegrity_rs, tensegrity_rs.cluster, tensegrity_rs.cli, tensegrity_rs.datasets"
    code = f"import sys, {modules}; print('ray' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.stdout.strip() == "False", out.stderr


def test_input_errors_travel_to_workers_and_back_as_themselves() -> None:
    # Ray pickles a task's exception: the class must be found again under its module name.
    import pickle

    error = pickle.loads(pickle.dumps(tr.TensegrityInputError("count: must be > 0")))
    assert type(error) is tr.TensegrityInputError and error.args == ("count: must be > 0",)
    assert type(error).__module__ == "tensegrity_rs._core"


def test_without_ray_the_ray_paths_say_how_to_install(monkeypatch, tmp_path, capsys) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails
    with pytest.raises(tr.TensegrityInputError, match=r"pip install tensegrity_rs\[cluster\]"):
        cluster.require_ray()
    argv = ["generate", "pool", "--count", "4", "--shards", "2", "--ray", "--quiet"]
    assert main([*argv, str(tmp_path / "pool")]) == 2
    assert "pip install tensegrity_rs[cluster]" in capsys.readouterr().err
    assert not (tmp_path / "pool").exists()


def test_an_address_is_never_taken_for_a_missing_out(tmp_path, capsys, monkeypatch) -> None:
    # `--ray HOST:PORT` with OUT left off must not run locally into a folder "HOST:PORT".
    monkeypatch.chdir(tmp_path)
    for address in ("127.0.0.1:1", "ray://10.0.0.1:10001", "auto", "local"):
        argv = ["generate", "pool", "--count", "4", "--shards", "2", "--ray", address]
        assert main(argv) == 2
        assert "OUT: the output path is missing" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    assert cluster.looks_like_address("10.0.0.1:6379") and not cluster.looks_like_address("out")
    # --num-cpus sizes a local instance only: refused, not ignored, elsewhere.
    for extra in ([], ["--ray", "127.0.0.1:1"]):
        argv = ["generate", "pool", "--count", "4", "--shards", "2", "--num-cpus", "2", *extra]
        assert main([*argv, "pool"]) == 2
        assert "--num-cpus: sizes the local Ray instance" in capsys.readouterr().err
    assert main(["train", "--num-cpus", "2", "--out", "runs"]) == 2
    assert "--num-cpus" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_damaged_job_stamp_is_refused_by_name(tmp_path) -> None:
    from tensegrity_rs.cli_train import _open_results

    job = {"structure": "abc", "arrays": "sha256:0"}
    tasks = _open_results(tmp_path / "grid", job)  # a new grid: the stamp, then its tasks
    assert tasks.is_dir() and sorted(p.name for p in (tmp_path / "grid").iterdir()) == [
        "job.json", "tasks"]  # fmt: skip
    for damaged in ("{trunc", "[1, 2]"):
        (tmp_path / "grid" / "job.json").write_text(damaged)
        with pytest.raises(tr.TensegrityInputError, match="is not the job.json of a grid"):
            _open_results(tmp_path / "grid", job)


@pytest.fixture(scope="module")
def ray():
    ray = pytest.importorskip(
        "ray", reason="Ray is not installed: pip install tensegrity_rs[cluster]"
    )
    # A short temporary directory of our own: Ray's socket paths must stay under 107 bytes.
    temp = tempfile.mkdtemp(prefix="ray-", dir="/tmp")
    # address="local": a new instance even where RAY_ADDRESS names a cluster.
    ray.init(address="local", num_cpus=2, include_dashboard=False, _temp_dir=temp,
             log_to_driver=False)  # fmt: skip
    yield ray
    ray.shutdown()
    shutil.rmtree(temp, ignore_errors=True)


def without(frame: pl.DataFrame, column: str) -> pl.DataFrame:
    return frame.drop(column) if column in frame.columns else frame


def test_shards_on_ray_equal_the_unsharded_files(ray, tmp_path: Path, monkeypatch) -> None:
    pool_args = ["generate", "pool", "--count", "90", "--seed", "3", "--quiet"]
    assert main([*pool_args, str(tmp_path / "pool.parquet")]) == 0
    assert main([*pool_args, "--shards", "3", "--ray", str(tmp_path / "pool")]) == 0
    assert main([*pool_args, "--shards", "3", str(tmp_path / "local")]) == 0
    whole, folder = tr.Pool.read(tmp_path / "pool.parquet"), tr.Pool.read(tmp_path / "pool")
    assert folder.frame.equals(whole.frame)
    assert {k: v for k, v in folder.metadata.items() if k != "shards"} == whole.metadata
    for i in range(3):  # Ray tasks and the single process write the same shard bytes
        name = shard_file(i, 3)
        assert (tmp_path / "pool" / name).read_bytes() == (tmp_path / "local" / name).read_bytes()

    # Labelling on the cluster puts the pool into the object store once, for all tasks.
    puts = []
    real_put = ray.put
    monkeypatch.setattr(ray, "put", lambda value: puts.append(type(value)) or real_put(value))
    label_args = ["generate", "openings", "--count", "50", "--seed", "8", "--quiet"]
    assert main([*label_args, "--pool", str(tmp_path / "pool.parquet"),
                 str(tmp_path / "labels.parquet")]) == 0  # fmt: skip
    assert main([*label_args, "--pool", str(tmp_path / "pool"), "--shards", "3", "--ray",
                 str(tmp_path / "labels")]) == 0  # fmt: skip
    assert puts == [tr.Pool]
    one = tr.Openings.read(tmp_path / "labels.parquet")
    labels = tr.Openings.read(tmp_path / "labels", pool=whole)
    assert labels.frame.equals(one.frame)
    assert {k: v for k, v in labels.metadata.items() if k != "shards"} == one.metadata


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # nothing listens there once closed


def test_bad_cluster_input_is_refused_before_any_work(ray, tmp_path, capsys) -> None:
    port = closed_port()
    out = tmp_path / "pool"
    # The instance of this module is running, so the address is checked by a fresh process.
    cmd = [sys.executable, "-m", "tensegrity_rs.cli", "generate", "pool", "--count", "4",
           "--shards", "2", "--ray", f"127.0.0.1:{port}", str(out)]  # fmt: skip
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert run.returncode == 2 and "cannot reach a Ray cluster at 127.0.0.1" in run.stderr
    with pytest.raises(tr.TensegrityInputError, match="not a Ray cluster address"):
        cluster._check_reachable("headnode")
    for bad in ("0", "-2", "two"):
        with pytest.raises(SystemExit):
            main(["generate", "pool", "--shards", bad, "--ray", str(out)])
        assert f"--shards: must be a positive integer, got '{bad}'" in capsys.readouterr().err
    assert main(["generate", "pool", "--count", "2", "--shards", "3", "--ray", str(out)]) == 2
    assert "would leave some empty" in capsys.readouterr().err
    assert main(["generate", "pool", "--count", "4", "--ray", str(out)]) == 2
    assert "pass --shards N" in capsys.readouterr().err
    assert not out.exists()
    # A task's own input error comes back as the one-line error, and no folder is left.
    tr.generate_pool(tr.six_bar(), 20, progress=False).write(tmp_path / "pool.parquet")
    pool = str(tmp_path / "pool.parquet")
    impossible = ["generate", "openings", "--pool", pool, "--quiet", "--count", "4",
                  "--distribution", "authors", "--width-range", "0.01,0.02"]  # fmt: skip
    assert main([*impossible, "--shards", "2", "--ray", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tensegrity: error: count: only 0 of the") and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pool.parquet"]


GRID = ["train", "--profile", "quick", "--set", "epochs=4", "--layouts", "10,20",
        "--pool-size", "300", "--openings", "400", "--no-progress"]  # fmt: skip


def results(out: Path) -> dict[str, object]:
    """What a grid run wrote: the table, runs (less timings), histories, checkpoints."""
    import torch

    got: dict[str, object] = {"table": (out / "quick" / "table1.md").read_text()}
    got["runs"] = without(pl.read_parquet(out / "quick" / "runs.parquet"), "seconds")
    got["history"] = pl.read_parquet(out / "quick" / "history.parquet")
    for model in ("quick-10", "quick-20"):
        weights = torch.load(out / "models" / model / "weights.pt")
        got[model] = {k: v.numpy() for k, v in weights.items()}
        got[model + "/metadata"] = (out / "models" / model / "metadata.json").read_text()
    return got


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], pl.DataFrame):
            assert a[key].equals(b[key]), key
        elif isinstance(a[key], dict):
            assert all(np.array_equal(a[key][k], b[key][k]) for k in a[key]), key
        else:
            assert a[key] == b[key], key


def test_grid_on_ray_equals_one_process_survives_a_dead_worker_and_resumes(
    ray, tmp_path: Path, monkeypatch, capsys
) -> None:
    assert main([*GRID, "--out", str(tmp_path / "single")]) == 0
    single = results(tmp_path / "single")

    # The first task's worker dies (os._exit) on its first attempt; Ray retries it.
    marker = tmp_path / "killed"
    monkeypatch.setenv(cluster.FAULT_MARKER_ENV, str(marker))
    out = tmp_path / "ray"
    puts = []
    real_put = ray.put
    monkeypatch.setattr(ray, "put", lambda value: puts.append(type(value)) or real_put(value))
    assert main([*GRID, "--out", str(out), "--ray"]) == 0
    assert puts == [dict]  # the training arrays, once for both tasks
    assert marker.read_text().startswith("killed worker")
    assert_same(results(out), single)
    monkeypatch.delenv(cluster.FAULT_MARKER_ENV)

    # Rerunning skips the finished tasks; a missing one is filled in, the other kept.
    kept = out / "quick" / "tasks" / "quick-10" / "runs.parquet"
    stamp = kept.stat().st_mtime_ns
    shutil.rmtree(out / "quick" / "tasks" / "quick-20")
    capsys.readouterr()
    assert main([*GRID, "--out", str(out), "--ray"]) == 0
    assert "1 already finished" in capsys.readouterr().out
    assert kept.stat().st_mtime_ns == stamp
    assert_same(results(out), single)

    # Another job's results folder is refused, and so is the single-process run's.
    other = [*GRID[:4], "epochs=3", *GRID[5:]]
    assert main([*other, "--out", str(out), "--ray"]) == 2
    assert "holds the results of another job (its profile differ" in capsys.readouterr().err
    assert main([*GRID, "--out", str(tmp_path / "single"), "--ray"]) == 2
    assert "not of a resumable" in capsys.readouterr().err
    job = json.loads((out / "quick" / "job.json").read_text())
    assert job["profile"]["epochs"] == 4 and job["device"] == "cpu"


def test_training_tasks_take_a_gpu_where_the_cluster_has_gpus(ray, monkeypatch) -> None:
    assert cluster.task_resources(None) == ({"num_cpus": 1}, "cpu")  # this instance: CPUs
    with pytest.raises(tr.TensegrityInputError, match="the Ray cluster has no GPU"):
        cluster.task_resources("cuda")
    monkeypatch.setattr(ray, "cluster_resources", lambda: {"CPU": 32.0, "GPU": 4.0})
    assert cluster.task_resources(None) == ({"num_cpus": 1, "num_gpus": 1}, "cuda")
    assert cluster.task_resources("cpu") == ({"num_cpus": 1}, "cpu")
    with pytest.raises(tr.TensegrityInputError, match="must be cpu or cuda"):
        cluster.task_resources("tpu")
