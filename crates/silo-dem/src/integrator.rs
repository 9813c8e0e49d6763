//! The paper's integrator (eq. 8): velocity Verlet with a velocity predictor, applied alike to
//! translation and rotation:
//!   r ← r + v dt + ½ a dt²;  v_p = v + a dt;  a' = F(r, v_p)/M;  v ← v + ½(a + a') dt.

/// Predictor for one coordinate: returns (r(t+dt), v_p(t+dt)).
#[inline(always)]
pub fn predict(r: f64, v: f64, a: f64, dt: f64) -> (f64, f64) {
    (r + v * dt + 0.5 * a * dt * dt, v + a * dt)
}

/// The predictor record of one grain for the next step, `[x, z, vx, vz, ω, R]`: centre and
/// velocities predicted by eq. 8 from position `(x, z)`, velocity `v = [vx, vz, ω]` and
/// acceleration `a = [ax, az, α]`, with its radius. One definition for the CPU backend and
/// the CUDA upload, so both start a step from bitwise the same prediction.
#[inline(always)]
pub fn predicted(x: f64, z: f64, v: [f64; 3], a: [f64; 3], radius: f64, dt: f64) -> [f64; 6] {
    let (px, vx) = predict(x, v[0], a[0], dt);
    let (pz, vz) = predict(z, v[1], a[1], dt);
    [px, pz, vx, vz, v[2] + a[2] * dt, radius]
}

/// Corrector for one coordinate: v(t+dt) = v(t) + ½(a(t) + a(t+dt)) dt.
#[inline(always)]
pub fn correct(v: f64, a_old: f64, a_new: f64, dt: f64) -> f64 {
    v + 0.5 * (a_old + a_new) * dt
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Constant acceleration is integrated exactly: r = r0 + v0 t + ½ a t², v = v0 + a t.
    #[test]
    fn free_fall_is_exact() {
        let (mut r, mut v, a, dt) = (10.0, 1.0, -981.0, 1e-3);
        for _ in 0..1000 {
            let (r1, _vp) = predict(r, v, a, dt);
            r = r1;
            v = correct(v, a, a, dt);
        }
        assert!((r - (10.0 + 1.0 - 0.5 * 981.0)).abs() < 1e-9);
        assert!((v - (1.0 - 981.0)).abs() < 1e-9);
    }
}
