"""Reading a structure back: Predictor.load, Pool.read and the structure rebuilt from stored
arrays (the metadata of a six-bar and a prism-500 pool file), median of repeated runs.

Run with ``OMP_NUM_THREADS=1 PYTHONPATH=$PWD python bench/structure_read.py`` from the
repository root. Reading verifies the stored nominal (one gradient evaluation and one
factorisation); it does not solve. The script also runs on a checkout from before
``Structure.from_nominal`` existed (it then times ``Structure(..., initial_guess=nominal)``,
the old read path), so before and after can be timed on one machine.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np  # noqa: E402

import tensegrity_rs as tr  # noqa: E402


def median_ms(f: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``f`` in milliseconds after one warm-up call."""
    f()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def from_stored_arrays(s: tr.Structure) -> Callable[[], object]:
    """Python ``Structure`` from the arrays a file stores (nominal positions included):
    ``from_nominal`` where it exists, else the old path (the stored nominal as the guess)."""
    args = (s.members, s.is_rod, s.stiffness, s.rest_lengths, s.nominal_positions, s.actuated)
    build = getattr(tr.Structure, "from_nominal", None)
    return (lambda: build(*args)) if build else (lambda: tr.Structure(*args))


def main() -> None:
    import torch

    from tensegrity_rs.predictor import OutputCodec, Predictor, StackedMLP

    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp())
    six = tr.six_bar()
    net = StackedMLP([0], 4, (64, 64), 24 + 36)
    codec = OutputCodec(np.zeros(4), np.ones(4), np.zeros(60), np.ones(60))
    saved = Predictor(six, net, codec, "raw", "regression").save(tmp / "model")
    pool_file = tr.generate_pool(six, 1000, progress=False).write(tmp / "pool.parquet")
    rows = [
        ("Predictor.load (six-bar, 64x64 net)", lambda: Predictor.load(saved), 50),
        ("Pool.read (six-bar, 1000 samples)", lambda: tr.Pool.read(pool_file), 50),
    ]
    big = tr.prism(500)
    big_file = tr.generate_pool(big, 10, progress=False).write(tmp / "prism.parquet")
    rows.append(("Pool.read (prism-500, 10 samples)", lambda: tr.Pool.read(big_file), 10))
    for name, s, repeats in [("six-bar", six, 2000), ("prism-500", big, 20)]:
        rows.append((f"Structure from stored arrays ({name})", from_stored_arrays(s), repeats))
    for name, f, repeats in rows:
        print(f"{name:45s} {median_ms(f, repeats):9.3f} ms")


if __name__ == "__main__":
    sys.exit(main())
