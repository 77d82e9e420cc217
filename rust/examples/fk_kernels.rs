//! Timings of the forward-kinematics kernels on the six-bar, and the core's dense f64 peak:
//! `cargo run --release --example fk_kernels` (best of several runs per kernel, one core).
//! The numbers feed docs/benchmarks.md (Forward kinematics, profile).

use std::hint::black_box;
use std::time::Instant;
use tensegrity::lanes::{row_start, LaneCholesky, LANES};
use tensegrity::linsolve::Tangent;
use tensegrity::six_bar;

/// Best time per call, in nanoseconds, of `f` run `calls` times, over `repeats` runs.
fn best_ns(calls: usize, repeats: usize, mut f: impl FnMut()) -> f64 {
    (0..repeats)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..calls {
                f();
            }
            t.elapsed().as_secs_f64() * 1e9 / calls as f64
        })
        .fold(f64::INFINITY, f64::min)
}

/// Independent multiply-add chains over `[f64; 4]` lanes, as the lock-step Cholesky
/// computes them (a multiplication and a subtraction each, no fused multiply-add): the
/// machine's peak for that arithmetic, in GFLOP/s.
fn peak_mul_sub_gflops() -> f64 {
    const CHAINS: usize = 12;
    let steps = 1_000_000;
    let v = black_box([1.0 + 1e-12; LANES]);
    let ns = best_ns(1, 5, || {
        let mut acc = [[1.0f64; LANES]; CHAINS];
        for _ in 0..steps {
            for a in acc.iter_mut() {
                for l in 0..LANES {
                    a[l] -= a[l] * v[l] - a[l];
                }
            }
        }
        black_box(acc);
    });
    // Each step of each chain: 2 flops (mul, sub) and one more sub, per lane.
    (steps * CHAINS * LANES * 3) as f64 / ns
}

fn main() {
    let s = six_bar();
    let dof = s.dof();
    let r = dof - 6;
    let x: Vec<f64> = s
        .nominal_positions()
        .iter()
        .enumerate()
        .map(|(k, v)| v + 0.01 * (k as f64 * 1.3).sin())
        .collect();
    let rest = s.rest_lengths();
    let pins = tensegrity::equilibrium::gauge_pins(&x);

    // The reference path: assembly of the free block and faer's Cholesky, one sample.
    let mut tangent = Tangent::new(&s, false);
    let faer = best_ns(20_000, 7, || {
        black_box(tangent.factor(&s, &x, &rest, &pins, 0.0, 1.0));
    });
    let mut rhs = vec![0.0; dof];
    let faer_solve = best_ns(20_000, 7, || {
        rhs.iter_mut().for_each(|v| *v = 1.0);
        for &p in &pins {
            rhs[p] = 0.0;
        }
        tangent.solve_in_place(&mut rhs);
        black_box(&rhs);
    });

    // The lock-step Cholesky of four copies of one matrix.
    let mut h = vec![0.0; dof * dof];
    tensegrity::energy::hessian_dense(&s, &x, &rest, &mut h);
    let free: Vec<usize> = (0..dof).filter(|k| !pins.contains(k)).collect();
    let mut chol = LaneCholesky::new(dof);
    let load = |chol: &mut LaneCholesky| {
        chol.clear(r);
        for (i, &fi) in free.iter().enumerate() {
            for (j, &fj) in free.iter().enumerate().take(i + 1) {
                chol.set(row_start(i) + j, [h[fj * dof + fi]; LANES]);
            }
        }
    };
    let load_only = best_ns(20_000, 7, || load(&mut chol));
    let lanes_factor = best_ns(20_000, 7, || {
        load(&mut chol);
        black_box(chol.factor());
    }) - load_only;
    let mut b = vec![[1.0; LANES]; r];
    let lanes_solve = best_ns(20_000, 7, || {
        b.iter_mut().for_each(|v| *v = [1.0; LANES]);
        chol.solve(&mut b);
        black_box(&b);
    });

    let chol_flops = (r * r * r) as f64 / 3.0;
    let peak = peak_mul_sub_gflops();
    println!("six-bar, {r} free coordinates, one core");
    println!(
        "reference: assembly + faer LLT {faer:.0} ns, faer solve {faer_solve:.0} ns (one sample)"
    );
    println!(
        "lock-step: LLT {lanes_factor:.0} ns for {LANES} samples ({:.0} ns per sample, {:.1} \
         GFLOP/s), solve {lanes_solve:.0} ns ({:.0} per sample)",
        lanes_factor / LANES as f64,
        chol_flops * LANES as f64 / lanes_factor,
        lanes_solve / LANES as f64,
    );
    println!(
        "peak of independent [f64; {LANES}] multiply/subtract chains (no FMA): {peak:.1} GFLOP/s"
    );
}
