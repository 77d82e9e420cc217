"""Benchmark: direct fitting (best_fit) and narrowest_along against vectorised numpy.

Builds a real pool (six-bar equilibria, cables uniform in 0.25 +/- 0.05), draws K opening
normals uniformly on the sphere with gaps ``narrowest_along * U(1, 1.25)``, then times the
Rust functions on the full problem and the numpy baseline on a subset of the openings
(numpy is O(N K); its time is extrapolated linearly in K and said so). Also reports how
much wider the SVD opening is than the exact minimum-width opening over the pool.

Then times the exact minimum width (``min_width_opening``) of single large point clouds
(uniform in a cube, and on a sphere, where every point is a hull vertex) against a numpy
brute force over random directions, which can only bound the minimum from above: ours
is asserted at or below it. (The previous exact O(n^4) algorithm survives only as a Rust
test reference; its timings come from ``cargo test --release -p tensegrity geometry --
--ignored --nocapture``.)

    python bench/openings.py                      # N = K = 50,000
    python bench/openings.py --pool 5000 --openings 5000
    python bench/openings.py --clouds-only        # just the point clouds
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import tensegrity_rs as tr


def np_widths(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N, D) widths of (N, n, 3) along unit (D, 3)."""
    p = (x.reshape(-1, 3) @ d.T).reshape(x.shape[0], x.shape[1], d.shape[0])
    return p.max(axis=1) - p.min(axis=1)


def np_best_fit(costs, x, d, h, chunk=64):
    out = np.empty(len(d), np.int64)
    for s in range(0, len(d), chunk):
        w = np_widths(x, d[s : s + chunk])
        masked = np.where(w <= h[s : s + chunk], costs[:, None], np.inf)
        index = masked.argmin(axis=0)
        out[s : s + chunk] = np.where(np.isfinite(masked.min(axis=0)), index, -1)
    return out


def np_narrowest(x, d, chunk=64):
    return np.concatenate(
        [np_widths(x, d[s : s + chunk]).min(axis=0) for s in range(0, len(d), chunk)]
    )


def timed(f):
    t = time.perf_counter()
    out = f()
    return out, time.perf_counter() - t


def best_of(f, repeats: int):
    """The output and the least time over ``repeats`` calls (the machine may be shared)."""
    runs = [timed(f) for _ in range(repeats)]
    return runs[0][0], min(t for _, t in runs)


def np_sampled_min_width(x: np.ndarray, d: np.ndarray, chunk: int = 2048) -> float:
    """The least width of (n, 3) ``x`` over the unit directions ``d`` (K, 3)."""
    return min(float(np.ptp(x @ d[s : s + chunk].T, axis=0).min()) for s in range(0, len(d), chunk))


def clouds(sizes, directions: int, repeats: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(directions, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    print(
        f"exact minimum width of one point cloud: ours (min_width_opening) against numpy "
        f"widths along {directions} random directions; best of {repeats}"
    )
    for n in sizes:
        sphere = rng.normal(size=(n, 3))
        sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
        for name, x in (("cube", rng.uniform(-1.0, 1.0, (n, 3))), ("sphere", sphere)):
            (_, ours), t_ours = best_of(lambda x=x: tr.min_width_opening(x), repeats)
            sampled, t_np = best_of(lambda x=x: np_sampled_min_width(x, d), repeats)
            assert ours <= sampled + 1e-12, (name, n, ours, sampled)
            print(
                f"  {name:6} n={n:5}: ours {t_ours * 1e3:8.2f} ms (width {ours:.6f}); "
                f"numpy sampling {t_np * 1e3:8.1f} ms (width {sampled:.6f}, "
                f"+{(sampled - ours) / ours:.1e}); ratio {t_np / t_ours:.0f}x"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pool", type=int, default=50_000, help="pool size N")
    parser.add_argument("--openings", type=int, default=50_000, help="openings K")
    parser.add_argument("--numpy-openings", type=int, default=1000, help="numpy subset of K")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cloud-sizes", default="100,400,2000", help="point cloud sizes")
    parser.add_argument("--directions", type=int, default=20_000, help="numpy samples")
    parser.add_argument("--repeats", type=int, default=5, help="best of, for the clouds")
    parser.add_argument("--clouds-only", action="store_true", help="only the point clouds")
    args = parser.parse_args()
    sizes = [int(v) for v in args.cloud_sizes.split(",")]
    if args.clouds_only:
        clouds(sizes, args.directions, args.repeats, args.seed)
        return
    threads = args.threads or os.cpu_count()
    rng = np.random.default_rng(args.seed)
    s = tr.six_bar()

    rest = s.full_rest_lengths(rng.uniform(0.2, 0.3, (args.pool, 24)))
    eq, t_fk = timed(lambda: tr.solve_equilibrium(s, rest, threads=threads))
    x, ok = eq.positions, eq.ok
    print(
        f"pool: {args.pool} six-bar equilibria in {t_fk:.2f} s ({int(ok.sum())} usable), "
        f"threads={threads}"
    )

    d = rng.normal(size=(args.openings, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    sub = min(args.numpy_openings, args.openings)
    scale = args.openings / sub

    narrow, t_narrow = timed(lambda: tr.narrowest_along(x, d, ok, threads=threads))
    np_narrow, t_np_narrow = timed(lambda: np_narrowest(x[ok], d[:sub]))
    assert np.allclose(narrow[:sub], np_narrow, rtol=1e-13)
    print(
        f"narrowest_along K={args.openings}: rust {t_narrow:.2f} s; numpy {t_np_narrow:.2f} s "
        f"on {sub} openings -> {t_np_narrow * scale:.1f} s extrapolated; "
        f"ratio {t_np_narrow * scale / t_narrow:.0f}x"
    )

    h = narrow * rng.uniform(1.0, 1.25, args.openings)
    fit, t_fit = timed(lambda: tr.best_fit(s, rest, x, d, h, usable=ok, threads=threads))
    costs = np.where(ok, tr.criterion_costs(s, rest, x), np.inf)
    np_index, t_np_fit = timed(lambda: np_best_fit(costs, x, d[:sub], h[:sub]))
    assert (fit.index[:sub] == np_index).all()
    print(
        f"best_fit K={args.openings}: rust {t_fit:.2f} s ({fit.num_unfitted} unfitted); "
        f"numpy {t_np_fit:.2f} s on {sub} openings -> {t_np_fit * scale:.1f} s "
        f"extrapolated; ratio {t_np_fit * scale / t_fit:.0f}x"
    )

    (_, exact), t_exact = timed(lambda: tr.min_width_opening(x[ok], threads=threads))
    (_, svd), t_svd = timed(lambda: tr.svd_opening(x[ok], threads=threads))
    excess = svd - exact
    print(
        f"exact min width of {int(ok.sum())} configurations: {t_exact:.2f} s "
        f"(SVD openings {t_svd:.3f} s)"
    )
    print(
        f"SVD opening wider than the exact minimum: mean {excess.mean():.4f} "
        f"({(excess / exact).mean():.1%}), worst {excess.max():.4f} "
        f"({(excess / exact).max():.1%}); exact min width range "
        f"{exact.min():.4f}..{exact.max():.4f}"
    )
    clouds(sizes, args.directions, args.repeats, args.seed)


if __name__ == "__main__":
    main()
