"""Forward-kinematics benchmark: our Rust solver against two baselines, in one run.

Run with ``make bench`` or ``python bench/fk.py``. Six-bar workload: 4000 rest-length
vectors, cables uniform in 0.25 +/- 0.05 (seed 0), rods nominal, every solve started from
the nominal shape, converged when the largest net node force is at most 1e-9.

Our solver runs with both FK methods, interleaved in one process: ``lockstep`` (the
default: four samples factored together, one per SIMD lane) and ``reference`` (faer's
one-sample dense Cholesky, the solver before it); the bench checks that they give the same
answers (flags equal, shapes within 1e-10) and prints the ratio of their times.

Baselines: (a) scipy L-BFGS-B with the analytic gradient (a subset of samples: it is slow),
(b) a vectorised numpy damped Newton over the whole batch, written here, its gauge fixed by
adding the rigid-body modes to the Hessian. Shapes are compared in the body frame (centroid
at the origin, Kabsch-rotated onto the nominal shape, as ``frame="body"`` does).
"""

from __future__ import annotations

import os
import time

# Single-threaded BLAS for the baselines: threaded OpenBLAS on 36x36 problems only adds
# contention (scipy's L-BFGS-B ran 60x slower with it on this machine).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.optimize  # noqa: E402

import tensegrity_rs as tr  # noqa: E402

SAMPLES = 4000
SCIPY_SAMPLES = 200
TOL = 1e-9
# Levenberg factorisations that fail (shift too small) per solve, on average, for this
# workload: counted by `cargo run --release --example fk_kernels` (bench/fk_kernels.rs).
FAILED_FACTORISATIONS = 1.36
LOOSE = 1e-6  # the tolerance L-BFGS-B can reach (its energy decrease test stalls near 1e-7)
SEED = 0


# Model in numpy (the baselines' own code) ----------------------------------------------------
class Model:
    """Member arrays of a structure, for numpy energy, gradient and Hessian."""

    def __init__(self, s: tr.Structure) -> None:
        self.i, self.j = np.asarray(s.members).T
        self.mu = np.asarray(s.stiffness, dtype=np.float64)
        self.n = s.num_nodes
        self.incidence = s.connectivity_matrix()

    def lengths(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Member vectors (..., m, 3) and lengths (..., m) for positions (..., n, 3)."""
        d = x[..., self.i, :] - x[..., self.j, :]
        return d, np.linalg.norm(d, axis=-1)

    def energy(self, x: np.ndarray, rest: np.ndarray) -> np.ndarray:
        _, length = self.lengths(x)
        return 0.5 * (self.mu * (length - rest) ** 2).sum(axis=-1)

    def gradient(self, x: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """Energy gradient (..., n, 3): the incidence matrix maps member forces to nodes."""
        d, length = self.lengths(x)
        f = (self.mu * (1.0 - rest / length))[..., None] * d
        return np.einsum("mn,...mk->...nk", self.incidence, f)

    def hessian(self, x: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """Batched Hessian (B, 3n, 3n)."""
        d, length = self.lengths(x)
        ratio = rest / length
        unit = d / length[..., None]
        eye = np.eye(3)
        k = self.mu[:, None, None] * (
            (1.0 - ratio)[..., None, None] * eye
            + ratio[..., None, None] * unit[..., :, None] * unit[..., None, :]
        )
        b = x.shape[0]
        h = np.zeros((b, self.n, 3, self.n, 3))
        for m in range(len(self.i)):
            i, j = self.i[m], self.j[m]
            h[:, i, :, i, :] += k[:, m]
            h[:, j, :, j, :] += k[:, m]
            h[:, i, :, j, :] -= k[:, m]
            h[:, j, :, i, :] -= k[:, m]
        return h.reshape(b, 3 * self.n, 3 * self.n)


def max_node_force(g: np.ndarray) -> np.ndarray:
    return np.linalg.norm(g, axis=-1).max(axis=-1)


def body_frame(x: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Centre each (n, 3) configuration and rotate it onto the centred reference (Kabsch)."""
    x = x - x.mean(axis=-2, keepdims=True)
    q = reference - reference.mean(axis=0)
    cov = np.einsum("nk,bnl->bkl", q, x)  # sum_n q_n p_n^T
    u, _, vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= sign[:, None]
    rot = u @ vt
    return np.einsum("bkl,bnl->bnk", rot, x)


# Baseline (a): scipy L-BFGS-B --------------------------------------------------------------
def scipy_solve(
    model: Model, x0: np.ndarray, rest: np.ndarray, tol: float
) -> tuple[np.ndarray, int]:
    def fun(flat: np.ndarray) -> tuple[float, np.ndarray]:
        x = flat.reshape(-1, 3)
        return float(model.energy(x, rest)), model.gradient(x, rest).ravel()

    # gtol bounds the largest gradient component; tol/sqrt(3) makes every node force <= tol.
    res = scipy.optimize.minimize(
        fun,
        x0.ravel(),
        jac=True,
        method="L-BFGS-B",
        options={"gtol": tol / np.sqrt(3), "ftol": 0.0, "maxiter": 20000, "maxcor": 20},
    )
    return res.x.reshape(-1, 3), res.nit


# Baseline (b): vectorised numpy damped Newton ----------------------------------------------
def rigid_modes(x: np.ndarray) -> np.ndarray:
    """(B, 3n, 6) orthonormal basis of the rigid motions at each configuration."""
    b, n, _ = x.shape
    c = x - x.mean(axis=1, keepdims=True)
    modes = np.zeros((b, n, 3, 6))
    for a in range(3):
        modes[:, :, a, a] = 1.0
        axis = np.zeros(3)
        axis[a] = 1.0
        modes[:, :, :, 3 + a] = np.cross(axis, c)
    q, _ = np.linalg.qr(modes.reshape(b, 3 * n, 6))
    return q


def numpy_newton(
    model: Model, x0: np.ndarray, rest: np.ndarray, max_iter: int = 100
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Damped Newton on a whole batch; gauge fixed by adding the rigid modes to H."""
    b = rest.shape[0]
    x = np.broadcast_to(x0, (b, *x0.shape)).copy()
    iterations = np.zeros(b, dtype=np.int64)
    scale = 2.0 * model.mu.sum() / (3 * model.n)
    shift = np.zeros(b)
    eye = np.eye(3 * model.n)
    for _ in range(max_iter):
        g = model.gradient(x, rest)
        active = max_node_force(g) > TOL
        if not active.any():
            break
        xa, ra, ga = x[active], rest[active], g[active].reshape(active.sum(), -1)
        iterations[active] += 1
        q = rigid_modes(xa)
        h = model.hessian(xa, ra) + scale * q @ q.transpose(0, 2, 1)
        e0 = model.energy(xa, ra)
        sa = shift[active]
        # Levenberg: raise the shift until the system is positive definite (per sample).
        step = np.zeros_like(ga)
        todo = np.ones(len(sa), dtype=bool)
        while todo.any():
            hs = h[todo] + sa[todo, None, None] * eye
            try:
                chol = np.linalg.cholesky(hs)
            except np.linalg.LinAlgError:
                eig_ok = np.linalg.eigvalsh(hs)[:, 0] > 0
                idx = np.flatnonzero(todo)
                sa[idx[~eig_ok]] = np.maximum(10 * sa[idx[~eig_ok]], 1e-6 * scale)
                continue
            y = np.linalg.solve(chol, -ga[todo][..., None])
            step[todo] = np.linalg.solve(chol.transpose(0, 2, 1), y)[..., 0]
            todo[:] = False
        slope = (step * ga).sum(axis=1)
        alpha = np.ones(len(sa))
        pending = np.ones(len(sa), dtype=bool)
        for _ in range(40):
            trial = xa + (alpha[:, None] * step).reshape(xa.shape)
            e1 = model.energy(trial, ra)
            ok = e1 <= e0 + 1e-4 * alpha * np.minimum(slope, 0) + 1e-13 * (1 + np.abs(e0))
            pending &= ~ok
            if not pending.any():
                break
            alpha[pending] *= 0.5
        x[active] = xa + (alpha[:, None] * step).reshape(xa.shape)
        sa = np.where(alpha == 1.0, np.where(sa * 0.1 < 1e-10 * scale, 0.0, sa * 0.1), sa)
        shift[active] = sa
    converged = max_node_force(model.gradient(x, rest)) <= TOL
    return x, converged, iterations


# Helpers -----------------------------------------------------------------------------------
def timed(f, repeat: int = 3):  # noqa: ANN001, ANN201
    """Best wall time of `repeat` calls and the last result."""
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def interleaved(calls: dict, repeat: int = 5) -> tuple[dict, dict]:  # noqa: ANN001
    """All wall times of each call, run in turn `repeat` times, and each last result."""
    times: dict = {k: [] for k in calls}
    out = {}
    for _ in range(repeat):
        for k, f in calls.items():
            t = time.perf_counter()
            out[k] = f()
            times[k].append(time.perf_counter() - t)
    return times, out


def cpu_peak_gflops() -> tuple[str, float, float]:
    """CPU model, clock (GHz) and rough double-precision peak of all cores (AVX-512, 2 FMA)."""
    name, mhz = "unknown", 2000.0
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
            if line.startswith("cpu MHz"):
                mhz = float(line.split(":", 1)[1])
    flags = open("/proc/cpuinfo").read()
    width = 8 if "avx512f" in flags else 4  # doubles per vector
    per_core = mhz / 1000 * width * 2 * 2  # 2 FMA units, 2 flops per FMA
    return name, mhz / 1000, per_core * (os.cpu_count() or 1)


def flops_per_factorisation(s: tr.Structure) -> dict[str, float]:
    """Floating-point operations of one Newton factorisation of the dense path (a fused
    multiply-add counts 2). The dense path factors only the free coordinates: dof minus the
    six pinned by the gauge."""
    dof, m = 3 * s.num_nodes, s.num_members
    free = dof - 6
    return {
        # member vector and length 9 (sqrt 1), block 6 values ~14, 21 scatter adds
        "hessian assembly": m * (10 + 14 + 21),
        "cholesky (free coordinates)": free**3 / 3,
        "triangular solves": 2 * free**2,
    }


def flops_per_step(s: tr.Structure) -> dict[str, float]:
    """Operations of one accepted Newton step outside the factorisation."""
    m = s.num_members
    return {
        "energy + gradient": m * 30,
        "line-search energies (1.2 per step)": 1.2 * m * 15,
    }


def main() -> None:
    s = tr.six_bar()
    model = Model(s)
    rng = np.random.default_rng(SEED)
    cables = rng.uniform(0.20, 0.30, size=(SAMPLES, len(s.actuated_indices)))
    rest = s.full_rest_lengths(cables)
    x0 = np.asarray(s.nominal_positions)
    name, ghz, peak = cpu_peak_gflops()
    print(
        f"machine: {name}, {os.cpu_count()} cores, {ghz:.2f} GHz (rough peak {peak:.0f} "
        "GFLOP/s double, all cores)"
    )
    print(f"six-bar: {SAMPLES} samples, cables U(0.20, 0.30), seed {SEED}, tol {TOL:g}\n")

    tr.solve_equilibrium(s, rest[:100], threads=1)  # warm-up
    methods = ("lockstep", "reference")
    spans, results = interleaved(
        {m: lambda m=m: tr.solve_equilibrium(s, rest, threads=1, method=m) for m in methods}
    )
    t1, ours = min(spans["lockstep"]), results["lockstep"]
    t_ref, ref = min(spans["reference"]), results["reference"]
    t2, ours2 = timed(lambda: tr.solve_equilibrium(s, rest, threads=2))
    assert np.array_equal(ours.positions, ours2.positions), "thread count changed results"
    _, ref2 = timed(lambda: tr.solve_equilibrium(s, rest, threads=2, method="reference"), 1)
    assert np.array_equal(ref.positions, ref2.positions), "thread count changed results"

    sub = slice(0, SCIPY_SAMPLES)
    scipy_at = {}
    for tol in (TOL, LOOSE):
        t = time.perf_counter()
        runs = [scipy_solve(model, x0, r, tol) for r in rest[sub]]
        t = (time.perf_counter() - t) / SCIPY_SAMPLES
        x = np.stack([x for x, _ in runs])
        force = max_node_force(model.gradient(x, rest[sub]))
        scipy_at[tol] = (t, x, force <= tol, np.array([n for _, n in runs]), force)
    t_loose, ours_loose = timed(lambda: tr.solve_equilibrium(s, rest, threads=1, tol=LOOSE))

    t_np, (x_np, np_conv, np_iter) = timed(lambda: numpy_newton(model, x0, rest), repeat=1)

    rows = [
        (f"ours, 1 thread, tol {TOL:g}", t1 / SAMPLES, ours.converged, ours.iterations),
        (
            f"ours (reference), 1 thread, tol {TOL:g}",
            t_ref / SAMPLES,
            ref.converged,
            ref.iterations,
        ),
        (f"ours, 2 threads, tol {TOL:g}", t2 / SAMPLES, ours2.converged, ours2.iterations),
        (f"numpy batched Newton, tol {TOL:g}", t_np / SAMPLES, np_conv, np_iter),
        (f"scipy L-BFGS-B*, tol {TOL:g}", *scipy_at[TOL][0:1], *scipy_at[TOL][2:4]),
        (
            f"ours, 1 thread, tol {LOOSE:g}",
            t_loose / SAMPLES,
            ours_loose.converged,
            ours_loose.iterations,
        ),
        (f"scipy L-BFGS-B*, tol {LOOSE:g}", *scipy_at[LOOSE][0:1], *scipy_at[LOOSE][2:4]),
    ]
    print(f"{'method':<40}{'solves/s':>10}{'us/solve':>12}{'converged':>11}{'mean iter':>11}")
    for label, t, conv, it in rows:
        print(f"{label:<40}{1 / t:>10.0f}{1e6 * t:>12.1f}{conv.mean():>10.2%}{it.mean():>11.2f}")
    print(
        f"* scipy on the first {SCIPY_SAMPLES} samples only (slow); at tol {TOL:g} its median"
        f" final max node force is {np.median(scipy_at[TOL][4]):.1e}"
    )
    print(
        f"\nstable (ours): {ours.stable.mean():.2%}; converged and stable: {ours.ok.mean():.2%}"
        " (target converged >= 99%)"
    )
    t_sc, t_sc_loose = scipy_at[TOL][0], scipy_at[LOOSE][0]
    print(
        f"speed-up per solve, ours 1 thread vs scipy L-BFGS-B at the same tol {LOOSE:g}: "
        f"{t_sc_loose / (t_loose / SAMPLES):.0f}x (target >= 100x)"
    )
    print(
        f"speed-up per solve, ours 1 thread at tol {TOL:g} vs scipy at tol {TOL:g} (which it "
        f"does not reach): {t_sc / (t1 / SAMPLES):.0f}x"
    )
    print(
        f"speed-up per solve, ours 1 thread vs numpy batched Newton (tol {TOL:g}): {t_np / t1:.0f}x"
    )
    print(f"two threads vs one: {t1 / t2:.2f}x (target >= 1.6x)")
    us = {m: ", ".join(f"{1e6 * t / SAMPLES:.1f}" for t in spans[m]) for m in methods}
    print(
        f"lockstep vs reference, 1 thread, same run: {t_ref / t1:.2f}x (best of each; target"
        f" >= 2x); us/solve lockstep [{us['lockstep']}], reference [{us['reference']}]"
    )
    gap = np.abs(ours.positions - ref.positions).max()
    same = np.array_equal(ours.converged, ref.converged) and np.array_equal(ours.stable, ref.stable)
    print(
        f"lockstep vs reference answers: max |position difference| {gap:.1e} (target <= 1e-10),"
        f" same converged/stable flags: {same}, same iteration counts: "
        f"{np.mean(ours.iterations == ref.iterations):.2%}"
    )

    # Agreement of the shapes in the body frame.
    ref = x0
    x_scipy, scipy_conv = scipy_at[LOOSE][1], scipy_at[LOOSE][2]
    both = ours.converged[sub] & scipy_conv
    d_scipy = np.abs(body_frame(x_scipy, ref) - ours.positions[sub])[both].max()
    both_np = ours.converged & np_conv
    d_np = np.abs(body_frame(x_np, ref) - ours.positions)[both_np].max()
    print(
        f"max |position difference| in the body frame, ours (tol {TOL:g}) vs scipy (tol "
        f"{LOOSE:g}): {d_scipy:.1e} ({both.sum()} samples); vs numpy Newton (tol {TOL:g}): "
        f"{d_np:.1e} ({both_np.sum()} samples)"
    )

    # FLOP count and achieved rate.
    parts, steps = flops_per_factorisation(s), flops_per_step(s)
    mean_it = ours.iterations.mean()
    factorisations = mean_it + 1 + FAILED_FACTORISATIONS  # + the stability check
    per_solve = sum(parts.values()) * factorisations + sum(steps.values()) * mean_it
    print(
        "\nFLOPs per factorisation (six-bar, dof 36, 30 free): "
        + ", ".join(f"{k} {v:.0f}" for k, v in parts.items())
        + "; per Newton step besides: "
        + ", ".join(f"{k} {v:.0f}" for k, v in steps.items())
    )
    print(
        f"per solve ({factorisations:.2f} factorisations: {mean_it:.2f} steps, the stability"
        f" check, {FAILED_FACTORISATIONS} failed Levenberg tries on average, counted by "
        f"bench/fk_kernels.rs): {per_solve / 1e3:.0f} kFLOP"
    )
    rate_ref = per_solve * SAMPLES / t_ref / 1e9
    print(f"achieved reference, 1 thread: {rate_ref:.2f} GFLOP/s")
    for label, t, cores in (("1 thread", t1, 1), ("2 threads", t2, 2)):
        rate = per_solve * SAMPLES / t / 1e9
        print(
            f"achieved {label}: {rate:.2f} GFLOP/s = {rate / (peak * cores / os.cpu_count()):.1%}"
            f" of the {cores}-core peak"
        )

    scaling()


def scaling() -> None:
    """Time per solve against structure size: prism(p), verticals shortened by 2%.

    Dense with both methods (lock-step: one sample alone, three lanes idle, and per sample
    of a batch of 8 copies; reference: faer, one sample) against the sparse path, one
    solve from nominal. The default switches to sparse above ``dense_max_nodes`` = 100
    nodes (p = 50); lock-step runs up to 24 nodes (p = 12), dense beyond that is the
    reference whatever ``method`` says.
    """
    print("\nscaling: prism(p), vertical cables' rest lengths x0.98, one solve from nominal (ms)")
    print(
        f"{'p':>5}{'nodes':>7}{'dof':>6}{'lockstep':>10}{'lockstep/8':>12}{'reference':>11}"
        f"{'sparse':>9}{'iter':>6}  status"
    )
    for p in (3, 10, 20, 30, 50, 70, 100, 300):
        s = tr.prism(p)
        u = np.asarray(s.rest_lengths)[s.actuated_indices] * 0.98
        rest = s.full_rest_lengths(u)
        out = {}
        cases = (
            ("lockstep", 10**9, "lockstep", 1),
            ("lockstep/8", 10**9, "lockstep", 8),
            ("reference", 10**9, "reference", 1),
            ("sparse", 0, "reference", 1),
        )
        for label, dmax, method, copies in cases:
            repeat = 1 if (label != "sparse" and p >= 300) else 3 if p >= 70 else 5
            batch = np.tile(rest, (copies, 1)) if copies > 1 else rest
            t, eq = timed(
                lambda s=s, r=batch, dmax=dmax, method=method: tr.solve_equilibrium(
                    s, r, threads=1, dense_max_nodes=dmax, method=method
                ),
                repeat=repeat,
            )
            out[label] = (t / copies, eq)
        eq = out["sparse"][1]
        gap = max(
            np.abs(out[k][1].positions - eq.positions).max() for k in ("lockstep", "reference")
        )
        print(
            f"{p:>5}{2 * p:>7}{6 * p:>6}"
            + "".join(
                f"{1e3 * out[k][0]:>{w}.2f}"
                for k, w in (("lockstep", 10), ("lockstep/8", 12), ("reference", 11), ("sparse", 9))
            )
            + f"{int(eq.iterations):>6}  {eq.status}, stable={bool(eq.stable)}, "
            f"dense-sparse gap {gap:.0e}"
        )


if __name__ == "__main__":
    main()
