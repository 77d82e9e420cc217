//! Opening geometry and the canonical body frame. Positions are flat `3n` slices.

use nalgebra::{Matrix3, Vector3};

/// Width of the configuration along the unit direction `a` (eq. 9): max - min of a.r_k.
pub fn width(x: &[f64], a: &[f64; 3]) -> f64 {
    let (lo, hi) = x
        .chunks_exact(3)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let s = a[0] * p[0] + a[1] * p[1] + a[2] * p[2];
            (lo.min(s), hi.max(s))
        });
    hi - lo
}

/// Moves the centroid of `x` to the origin.
pub fn center(x: &mut [f64]) {
    let n = (x.len() / 3) as f64;
    for a in 0..3 {
        let mean = x.iter().skip(a).step_by(3).sum::<f64>() / n;
        x.iter_mut().skip(a).step_by(3).for_each(|v| *v -= mean);
    }
}

/// The rotation `R` minimising `sum |R p_k - q_k|^2` for centred `p` and `q` (Kabsch).
pub fn kabsch_rotation(p: &[f64], q: &[f64]) -> Matrix3<f64> {
    let mut cov = Matrix3::zeros();
    for (pk, qk) in p.chunks_exact(3).zip(q.chunks_exact(3)) {
        cov += Vector3::new(qk[0], qk[1], qk[2]) * Vector3::new(pk[0], pk[1], pk[2]).transpose();
    }
    let svd = cov.svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Matrix3::identity(),
    };
    // Flip the weakest axis if needed so that R is a proper rotation.
    let d = (u * v_t).determinant().signum();
    u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t
}

/// Centres `x` and rotates it onto the centred `reference` (the body frame).
pub fn to_body_frame(x: &mut [f64], reference: &[f64]) {
    center(x);
    let r = kabsch_rotation(x, reference);
    for p in x.chunks_exact_mut(3) {
        let v = r * Vector3::new(p[0], p[1], p[2]);
        p.copy_from_slice(v.as_slice());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_frame_undoes_a_rigid_motion() {
        let reference: Vec<f64> = vec![
            1.0, 0.0, 0.0, -1.0, 0.2, 0.0, 0.0, 1.0, -0.3, 0.0, -1.2, 0.3,
        ];
        let mut reference_c = reference.clone();
        center(&mut reference_c);
        let rot = nalgebra::Rotation3::from_euler_angles(0.4, -1.1, 2.0);
        let mut moved: Vec<f64> = reference_c
            .chunks_exact(3)
            .flat_map(|p| {
                let v = rot * Vector3::new(p[0], p[1], p[2]) + Vector3::new(3.0, -2.0, 1.0);
                [v.x, v.y, v.z]
            })
            .collect();
        to_body_frame(&mut moved, &reference_c);
        for (a, b) in moved.iter().zip(&reference_c) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
