"""Dataset benchmark: a 50,000-configuration pool and 50,000 labelled openings, ours beside
straightforward numpy implementations of the same steps, in one run.

Run with ``PYTHONPATH=$PWD python bench/datasets.py [POOL OPENINGS]`` from the repository
root (defaults 50000 50000). Targets on 2 cores: pool <= 10 s, labelling <= 30 s.

Baselines (numpy, single-threaded BLAS, on a subset and extrapolated linearly: they are
slow, each subset's size is printed):
- pool: the same rest-length sampling done with numpy's generator, solved by the
  vectorised numpy damped Newton of bench/fk.py, then brought to the body frame;
- labelling: for the same openings as ours, the width of every pool configuration along
  each direction (one einsum per batch of openings), the narrowest usable width, the sampled
  gap between it and the nominal width, and the label as the lowest-cost usable
  configuration that fits; the subset's labels are checked equal to ours.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from fk import Model, body_frame, numpy_newton  # noqa: E402

import tensegrity_rs as tr  # noqa: E402

NUMPY_POOL = 2000
NUMPY_OPENINGS = 400
BATCH = 16


def numpy_pool(s: tr.Structure, count: int, spread: float, seed: int) -> np.ndarray:
    """Sample and solve ``count`` equilibria in numpy; (count, n, 3) body-frame positions."""
    rng = np.random.default_rng(seed)
    act = s.actuated_indices
    u = s.rest_lengths[act] + spread * rng.uniform(-1.0, 1.0, size=(count, len(act)))
    x, converged, _ = numpy_newton(Model(s), s.nominal_positions, s.full_rest_lengths(u))
    assert converged.mean() > 0.99
    return body_frame(x, s.nominal_positions)


def widths(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(K, N) widths of configurations (N, n, 3) along directions (K, 3) (eq. 9)."""
    proj = np.einsum("kd,nid->kni", d, x)
    return proj.max(axis=2) - proj.min(axis=2)


def bounds(pool: tr.Pool, w: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The range of sampled gaps: narrowest usable width and nominal width, in order."""
    narrow = np.where(pool.usable, w, np.inf).min(axis=1)
    wide = widths(pool.structure.nominal_positions[None], d)[:, 0]
    return np.minimum(narrow, wide), np.maximum(narrow, wide)


def numpy_labels(
    pool: tr.Pool, directions: np.ndarray, draws: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Gaps from the width fractions ``draws`` and labels (pool row, -1: none)."""
    s, x = pool.structure, pool.positions
    u = pool.actuated_rest_lengths
    cost = np.linalg.norm(u - s.rest_lengths[s.actuated_indices], axis=1)
    cost = np.where(pool.usable, cost, np.inf)
    gaps, labels = np.empty(len(directions)), np.empty(len(directions), dtype=np.int64)
    for lo in range(0, len(directions), BATCH):
        d = directions[lo : lo + BATCH]
        w = widths(x, d)
        a, b = bounds(pool, w, d)
        h = a + draws[lo : lo + BATCH] * (b - a)
        masked = np.where(w <= h[:, None], cost, np.inf)
        labels[lo : lo + BATCH] = np.where(
            np.isfinite(masked.min(axis=1)), masked.argmin(axis=1), -1
        )
        gaps[lo : lo + BATCH] = h
    return gaps, labels


def main() -> None:
    pool_count = int(sys.argv[1]) if len(sys.argv) > 1 else 50_000
    openings_count = int(sys.argv[2]) if len(sys.argv) > 2 else 50_000
    s = tr.six_bar()
    print(
        f"machine: {os.cpu_count()} cores; six-bar; pool {pool_count}, openings "
        f"{openings_count}; ours with threads=2\n"
    )

    tr.generate_pool(s, 200, progress=False)  # warm-up
    t = time.perf_counter()
    pool = tr.generate_pool(s, pool_count, seed=0, threads=2, progress=False)
    t_pool = time.perf_counter() - t
    t = time.perf_counter()
    numpy_pool(s, NUMPY_POOL, 0.05, 0)
    t_np_pool = (time.perf_counter() - t) * pool_count / NUMPY_POOL
    print(f"pool of {pool_count}: ours {t_pool:.2f} s (target <= 10 s), counts {pool.counts}")
    print(
        f"  numpy (sampling + batched damped Newton + body frame; {NUMPY_POOL} samples, "
        f"extrapolated): {t_np_pool:.1f} s; ratio numpy/ours {t_np_pool / t_pool:.1f}x"
    )

    t = time.perf_counter()
    labels = tr.label_openings(pool, openings_count, seed=0, threads=2, progress=False)
    t_label = time.perf_counter() - t
    print(
        f"\nlabelling {openings_count} openings: ours {t_label:.2f} s (target <= 30 s), "
        f"counts {labels.counts}"
    )

    # numpy on the first openings, with ours' directions and width fractions (the fraction
    # is recovered from ours' gap; the numpy timing then redoes the whole step).
    sub = labels.frame.head(NUMPY_OPENINGS)
    directions = np.ascontiguousarray(sub["direction"].to_numpy())
    a, b = bounds(pool, widths(pool.positions, directions), directions)
    draws = (sub["width"].to_numpy() - a) / (b - a)
    t = time.perf_counter()
    gaps, np_labels = numpy_labels(pool, directions, draws)
    t_np_label = (time.perf_counter() - t) * openings_count / NUMPY_OPENINGS
    ours_rows = np.searchsorted(pool.sample_id, sub["sample_id"].fill_null(0).to_numpy())
    ours_rows = np.where(sub["fitted"].to_numpy(), ours_rows, -1)
    agree = (np_labels == ours_rows).mean()
    print(
        f"  numpy (widths of every configuration per opening, batches of {BATCH}; "
        f"{NUMPY_OPENINGS} openings, extrapolated): {t_np_label:.1f} s; ratio numpy/ours "
        f"{t_np_label / t_label:.1f}x; labels equal to ours on the subset: {agree:.2%}; "
        f"max gap difference {np.abs(gaps - sub['width'].to_numpy()).max():.1e}"
    )


if __name__ == "__main__":
    main()
