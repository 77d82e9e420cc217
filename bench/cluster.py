"""Cluster benchmark: one pool job on 1 and 2 local Ray workers against the single-process
run, in one run: the overhead per Ray task and the speed-up.

Run with ``PYTHONPATH=$PWD python bench/cluster.py [COUNT SHARDS REPEATS]`` from the
repository root (defaults 80000 8 3; needs the ``cluster`` extra). Every configuration
makes the same job and writes it (a file, or a dataset folder), timed end to end:

- ``single, 2 threads``: ``generate_pool(threads=2)`` and ``Pool.write``, what a user runs
  without Ray;
- ``shards in-process, 1 thread``: the same shards one after another in this process
  (``threads=1``), the work the Ray tasks do without Ray;
- ``Ray, W workers``: a local instance of ``num_cpus=W``, one CPU and one thread per task,
  ``cluster.map_shards`` then ``write_folder`` (the driver writes shards as they finish).

The Ray instance's start (``ray.init`` and one warm-up job that starts the workers and
imports the package in them) is timed separately, not in the job. Overhead per task: on a
job of ``TINY`` shards of one sample each, where the work is negligible, the time per
shard on Ray less the time per shard in-process (submit, schedule, run, return the table
through the object store; both write the shard files). On the big job the difference says
little: with Ray the driver writes shard i while a worker solves shard i + 1, so even one
worker overlaps writing with solving. Each configuration runs REPEATS times,
interleaved; the minimum and the range are printed. The folders are checked equal to the
single-process pool (rows and metadata).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import tensegrity_rs as tr
from tensegrity_rs import cluster
from tensegrity_rs.datasets import local_shards, write_folder

TINY = 64


def timed(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def main() -> None:
    given = [int(a) for a in sys.argv[1:4]]
    count, shards, repeats = given + [80000, 8, 3][len(given) :]
    ray = cluster.require_ray()
    s = tr.six_bar()
    work = Path(tempfile.mkdtemp(prefix="bench-cluster-"))
    single = tr.generate_pool(s, count, seed=0, threads=2, progress=False)

    def run_single(k: int) -> None:
        tr.generate_pool(s, count, seed=0, threads=2, progress=False).write(
            work / f"one-{k}.parquet"
        )

    def run_local(k: int) -> None:
        parts = local_shards(tr.generate_pool, s, count, shards=shards, threads=1, seed=0)
        write_folder(work / f"local-{k}", shards, parts, progress=False)

    def run_ray(tag: str, k: int) -> None:
        parts = cluster.map_shards(tr.generate_pool, s, count, shards=shards, seed=0)
        write_folder(work / f"{tag}-{k}", shards, parts, progress=False)

    def tiny_local(k: int) -> None:
        parts = local_shards(tr.generate_pool, s, TINY, shards=TINY, threads=1)
        write_folder(work / f"tiny-local-{k}", TINY, parts, progress=False)

    def tiny_ray(tag: str, k: int) -> None:
        parts = cluster.map_shards(tr.generate_pool, s, TINY, shards=TINY)
        write_folder(work / f"tiny-{tag}-{k}", TINY, parts, progress=False)

    times: dict[str, list[float]] = {}
    starts: dict[str, list[float]] = {}
    tiny: dict[str, list[float]] = {}
    for k in range(repeats):
        times.setdefault("single, 2 threads", []).append(timed(run_single, k))
        times.setdefault("shards in-process, 1 thread", []).append(timed(run_local, k))
        tiny.setdefault("in-process", []).append(timed(tiny_local, k))
        for workers in (1, 2):
            tag = f"Ray, {workers} worker{'s' if workers > 1 else ''}"
            temp = tempfile.mkdtemp(prefix="ray-", dir="/tmp")
            t0 = time.perf_counter()
            ray.init(address="local", num_cpus=workers, include_dashboard=False, _temp_dir=temp,
                     log_to_driver=False)  # fmt: skip
            warm = cluster.map_shards(tr.generate_pool, s, 2 * workers, shards=workers)
            write_folder(work / f"warm-{workers}-{k}", workers, warm, progress=False)
            starts.setdefault(tag, []).append(time.perf_counter() - t0)
            times.setdefault(tag, []).append(timed(run_ray, tag, k))
            tiny.setdefault(tag, []).append(timed(tiny_ray, tag, k))
            ray.shutdown()
            shutil.rmtree(temp, ignore_errors=True)
    for tag in ("Ray, 1 worker", "Ray, 2 workers"):
        folder = tr.Pool.read(work / f"{tag}-0")
        assert folder.frame.equals(single.frame), tag
        assert {k: v for k, v in folder.metadata.items() if k != "shards"} == single.metadata
    print(f"pool job of {count} six-bar samples, {shards} shards, {repeats} repeats "
          "(min, range), end to end with writing:")  # fmt: skip
    for tag, ts in times.items():
        start = f"; instance start {min(starts[tag]):.2f} s" if tag in starts else ""
        print(f"  {tag:30s} {min(ts):6.2f} s  ({min(ts):.2f}-{max(ts):.2f}){start}")
    one, two = min(times["Ray, 1 worker"]), min(times["Ray, 2 workers"])
    for tag in ("Ray, 1 worker", "Ray, 2 workers"):
        base_ms = 1000 * min(tiny["in-process"]) / TINY
        per = [1000 * t / TINY - base_ms for t in tiny[tag]]
        print(f"overhead per task, {TINY} one-sample shards on {tag}: {min(per):.1f} ms "
              f"({min(per):.1f}-{max(per):.1f}; in-process {base_ms:.1f} ms a shard)")  # fmt: skip
    print(f"speed-up 2 workers / 1 worker: {one / two:.2f}x; against the single process "
          f"(2 threads): {min(times['single, 2 threads']) / two:.2f}x")  # fmt: skip
    print("folders equal to the single-process pool: rows and metadata (less the shard list)")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
