"""IK success and certified morphing on the six-bar: the benchmark of the shared LM loop.

IK: 200 targets made from known actuated rest lengths (cables 0.25 +/- U(0.04..0.14)),
four random nodes observed (12 outputs), from the nominal rest lengths; success means
converged (residual <= 1e-8) and stable. Morphing: 200 random directions, gaps a fraction
of the nominal width, nominal proposals, bounds (0.15, 0.35), one thread; every fitted
certificate is replayed from nominal with ``replay_path``.

    PYTHONPATH=$PWD python bench/morph.py
"""

from __future__ import annotations

import time

import numpy as np

import tensegrity_rs as tr
from tensegrity_rs.morphing import certify, replay_path


def ik(s: tr.Structure, count: int = 200) -> str:
    rng = np.random.default_rng(0)
    ok = iterations = 0
    start = time.perf_counter()
    for k in range(count):
        spread = 0.04 + 0.10 * (k % 4) / 3
        known = s.full_rest_lengths(0.25 + rng.uniform(-spread, spread, 24))
        eq = tr.solve_equilibrium(s, known)
        c = s.output_matrix(list(rng.choice(12, 4, replace=False)))
        result = tr.inverse_kinematics(s, c @ eq.positions.reshape(-1), c)
        ok += bool(result.converged and result.stable)
        iterations += result.iterations
    seconds = time.perf_counter() - start
    mean = iterations / count
    return f"IK: {ok}/{count} converged and stable, mean iterations {mean:.2f}, {seconds:.2f} s"


def morph(s: tr.Structure, count: int = 200) -> list[str]:
    v = np.random.default_rng(1).standard_normal((count, 3))
    a = v / np.linalg.norm(v, axis=1, keepdims=True)
    w0 = tr.width(s.nominal_positions, a)
    rows = []
    bounds = (0.15, 0.35)
    for fraction in (0.95, 0.9, 0.85, 0.8):
        h = fraction * w0
        start = time.perf_counter()
        out = certify(s, np.tile(s.rest_lengths, (count, 1)), a, h, bounds=bounds, threads=1)
        seconds = time.perf_counter() - start
        replayed = sum(replay_path(s, out.path[k], a[k], h[k], bounds=bounds).fits
                       for k in np.flatnonzero(out.fitted))  # fmt: skip
        rows.append(
            f"morph h = {fraction:.2f} w_nominal: fitted {out.fitted.mean():.3f}, replayed "
            f"{replayed}/{out.fitted.sum()}, mean iterations {out.iterations.mean():.2f}, "
            f"mean path steps {np.mean([len(p) for p in out.path]):.1f}, {seconds:.2f} s"
        )
    return rows


if __name__ == "__main__":
    robot = tr.six_bar()
    print(ik(robot))
    print("\n".join(morph(robot)))
