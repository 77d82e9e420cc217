//! The forward-kinematics kernels on the six-bar, timed one by one, and the core's peak
//! for the same arithmetic. One thread; best of several runs per number.
//!
//!     cargo run --release --example fk_kernels      # or: taskset -c 0 target/release/examples/fk_kernels
//!
//! The numbers feed docs/benchmarks.md (Forward kinematics: FLOPs, peak, profile).

use std::hint::black_box;
use std::time::Instant;
use tensegrity::equilibrium::{gauge_pins, solve_batch, Method, SolverSettings, Start};
use tensegrity::lanes::{peak_chains, row_start, LaneCholesky, CHAINS, LANES};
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

/// Six-bar rest lengths, cables uniform in 0.25 +/- 0.05 (the bench/fk.py workload's law).
fn samples(count: usize) -> Vec<f64> {
    let s = six_bar();
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    (0..count)
        .flat_map(|_| {
            let mut rest = s.rest_lengths();
            for k in s.actuated_indices() {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                rest[k] += 0.05 * (2.0 * ((state >> 11) as f64 / (1u64 << 53) as f64) - 1.0);
            }
            rest
        })
        .collect()
}

fn main() {
    // `fk_kernels lockstep` or `fk_kernels reference`: only whole solves of that method,
    // for a profiler (`perf record`, then `perf report --sort symbol`).
    if let Some(name) = std::env::args().nth(1) {
        let method = name.parse::<Method>().unwrap_or_else(|e| panic!("{e}"));
        let settings = SolverSettings {
            method,
            ..SolverSettings::default()
        };
        let batch = samples(4000);
        for _ in 0..20 {
            black_box(solve_batch(
                &six_bar(),
                &batch,
                Start::Nominal,
                &settings,
                1,
            ));
        }
        return;
    }
    let s = six_bar();
    let dof = s.dof();
    let r = dof - 6;
    // The nominal equilibrium: its pinned Hessian is positive definite.
    let x = s.nominal_positions().to_vec();
    let rest = s.rest_lengths();
    let pins = gauge_pins(&x);

    // The machine: independent fused multiply-add chains on the kernels' lanes.
    let steps = 2_000_000;
    let peak_ns = best_ns(1, 5, || {
        black_box(peak_chains(steps, black_box([1.0 - 1e-9; LANES])));
    });
    let peak = (steps * CHAINS * LANES * 2) as f64 / peak_ns;

    // The reference path: assembly of the free block and faer's Cholesky, one sample.
    let mut tangent = Tangent::new(&s, false);
    let faer = best_ns(20_000, 7, || {
        black_box(tangent.factor(&s, &x, &rest, &pins, 0.0, 1.0));
    });
    let mut h = vec![0.0; dof * dof];
    let assembly = best_ns(20_000, 7, || {
        tensegrity::energy::hessian_dense(&s, &x, &rest, &mut h);
        black_box(&h);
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
    // Both factorisations must succeed: a failed one stops early and would time nothing.
    load(&mut chol);
    assert_eq!(
        chol.factor([true; LANES]),
        [true; LANES],
        "a positive definite matrix"
    );
    assert!(tangent.factor(&s, &x, &rest, &pins, 0.0, 1.0));
    let load_only = best_ns(20_000, 7, || load(&mut chol));
    let lanes_factor = best_ns(20_000, 7, || {
        load(&mut chol);
        black_box(chol.factor([true; LANES]));
    }) - load_only;
    let mut b = vec![[1.0; LANES]; r];
    let lanes_solve = best_ns(20_000, 7, || {
        b.iter_mut().for_each(|v| *v = [1.0; LANES]);
        chol.solve(&mut b);
        black_box(&b);
    });

    // Whole solves: the bench/fk.py workload's law, both methods.
    let batch = samples(4000);
    let count = batch.len() / s.num_members();
    let mut per_solve = Vec::new();
    let mut factorizations = 0.0;
    let mut iterations = 0.0;
    for method in [Method::Lockstep, Method::Reference] {
        let settings = SolverSettings {
            method,
            ..SolverSettings::default()
        };
        let mut reports = Vec::new();
        let ns = best_ns(1, 5, || {
            reports = solve_batch(&s, &batch, Start::Nominal, &settings, 1).1;
        }) / count as f64;
        per_solve.push(ns);
        factorizations =
            reports.iter().map(|r| r.factorizations as f64).sum::<f64>() / count as f64;
        iterations = reports.iter().map(|r| r.iterations as f64).sum::<f64>() / count as f64;
    }

    let chol_flops = (r * r * r) as f64 / 3.0;
    println!("six-bar, {r} free coordinates, one thread, best of several runs");
    println!(
        "peak, {CHAINS} independent chains of fused multiply-adds on [f64; {LANES}]: {peak:.1} \
         GFLOP/s"
    );
    println!(
        "reference: assembly (full 36x36) {assembly:.0} ns; assembly of the free block + faer \
         LLT {faer:.0} ns; faer solve {faer_solve:.0} ns (one sample)"
    );
    println!(
        "lock-step: LLT {lanes_factor:.0} ns for {LANES} samples ({:.0} ns per sample, {:.1} \
         GFLOP/s = {:.0}% of the peak); solve {lanes_solve:.0} ns ({:.0} ns per sample)",
        lanes_factor / LANES as f64,
        chol_flops * LANES as f64 / lanes_factor,
        100.0 * chol_flops * LANES as f64 / lanes_factor / peak,
        lanes_solve / LANES as f64,
    );
    println!(
        "whole solves ({count} samples, cables 0.25 +/- 0.05): lockstep {:.1} us, reference \
         {:.1} us per solve ({:.2}x); {iterations:.2} Newton steps and {factorizations:.2} \
         factorisations per solve ({:.2} failed Levenberg tries)",
        per_solve[0] / 1e3,
        per_solve[1] / 1e3,
        per_solve[1] / per_solve[0],
        factorizations - iterations - 1.0,
    );
}
