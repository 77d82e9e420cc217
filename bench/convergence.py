"""Newton convergence of six-bar pools against the spread of the actuated rest lengths.

Run from the repository root with the extension built into ``tensegrity_rs/``::

    PYTHONPATH=$PWD python bench/convergence.py

Per spread: a pool of 2000 samples (seed 0, tol 1e-9, max_iter 100, every solve from the
nominal shape), its converged and stable counts, the median and largest Newton iteration
counts, and how many of the unconverged samples converge when solved again from the
positions where they stopped. A sample that converges on restart was no genuine failure:
the solver stalled (docs/benchmarks.md, "Convergence against spread"). Point ``PYTHONPATH``
at another copy of the package (an older build of the extension, say) to measure it.
``generate_pool`` refuses spread 0.25 itself (cables at rest length 0 would be drawn), so
0.249 stands for it.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import tensegrity_rs as tr  # noqa: E402

SPREADS = (0.05, 0.10, 0.15, 0.20, 0.24, 0.249)
SAMPLES = 2000
SEED = 0


def measure(structure: tr.Structure, spread: float) -> dict[str, float]:
    """Counts and iteration figures of one pool, and how its unconverged samples restart.

    Example:
        >>> row = measure(tr.six_bar(), 0.05)
        >>> row["converged"] <= row["samples"]
        True
    """
    pool = tr.generate_pool(structure, SAMPLES, spread=spread, seed=SEED, progress=False)
    frame = pool.frame
    converged = frame["converged"].to_numpy()
    iterations = frame["iterations"].to_numpy()
    failed = np.flatnonzero(~converged)
    restarted = 0
    if failed.size:
        again = tr.solve_equilibrium(
            structure, pool.rest_lengths[failed], pool.positions[failed]
        )
        restarted = int(again.converged.sum())
    return {
        "spread": spread,
        "samples": len(pool),
        "converged": int(converged.sum()),
        "stable": int(frame["stable"].to_numpy().sum()),
        "median_iter": float(np.median(iterations)),
        "max_iter": int(iterations.max()),
        "unconverged": int(failed.size),
        "restart_converged": restarted,
    }


def main() -> None:
    structure = tr.six_bar()
    print(f"package: {os.path.dirname(tr.__file__)}")
    print(f"six-bar pools: {SAMPLES} samples per spread, seed {SEED}, tol 1e-9, max_iter 100")
    print()
    header = "spread  converged  stable  median iter  max iter  unconverged  converge on restart"
    print(header)
    start = time.perf_counter()
    for spread in SPREADS:
        r = measure(structure, spread)
        print(
            f"{r['spread']:6.3f}  {r['converged']:9d}  {r['stable']:6d}  {r['median_iter']:11.1f}"
            f"  {r['max_iter']:8d}  {r['unconverged']:11d}  {r['restart_converged']:19d}"
        )
    print(f"\n({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
