//! Per-function parity between the kernels and the engine: `parity_contact` (kernels/parity.cu)
//! evaluates dem.cu's `normal_force`, `tangential_force`, `grain_contact`, `wall_contact` and
//! the integrator (`predict_r`, `predict_v`, `correct_v`) on a table of inputs; [`reference`]
//! evaluates silo-dem's Rust functions on the same table. They must agree bit for bit — the
//! whole engine's CPU/GPU identity rests on it — and a drift shows at the function that
//! drifted. The test runs on a GPU (scripts/gpu-run.sh `tests`, through the `silo_cuda-lib`
//! test binary); without one it skips visibly, and fails under `SILO_REQUIRE_CUDA=1`.

use crate::kernels::compile_ptx;
use cudarc::driver::{CudaContext, LaunchConfig, PushKernelArg};
use silo_dem::ContactLaw;
use silo_dem::contact::{grain_contact, normal_force, tangential_force, wall_contact};
use silo_dem::integrator::{correct, predicted};
use silo_plan::CapRule;

/// Inputs of one case: `k_n, k_s, γ_n, γ_s, μ (= μ_w), dt, dx, dz, dvx, dvz, ω_a, ω_b, R_a, R_b,
/// ζ, f_n, cap` (cap: `CapRule::code()`; how each function reads them: [`reference`]).
pub const PARITY_IN: usize = 17;
/// Outputs of one case (see [`reference`]).
pub const PARITY_OUT: usize = 24;

/// silo-dem's value of every output of `parity_contact` for inputs `x`:
/// `[0]` normal_force(ξ = dx, ξ̇ = dvx); `[1, 2]` tangential_force(f_n, v_s = dvz, ζ) and the
/// updated ζ; `[3..=8]` grain_contact (hit, f_n, f_s, n_x, n_z, ζ); `[9..=12]` wall_contact(gap =
/// dx, v_n = dvx, v_t = dvz, ω = ω_a, R = R_a) (hit, f_n, f_s, ζ); `[13..=18]` the predictor
/// record of a grain at (dx, dz) with v = (dvx, dvz, ω_a), a = (ω_b, f_n, ζ), radius R_a;
/// `[19..=21]` the corrector with a_new = (dx, dz, R_b); `[22, 23]` 0.
pub fn reference(x: &[f64; PARITY_IN]) -> [f64; PARITY_OUT] {
    let law = ContactLaw {
        k_n: x[0],
        k_s: x[1],
        gamma_n: x[2],
        gamma_s: x[3],
        cap: CapRule::ALL[(x[16] as usize).min(CapRule::ALL.len() - 1)],
    };
    let (mu, dt, dx, dz, dvx, dvz) = (x[4], x[5], x[6], x[7], x[8], x[9]);
    let (w_a, w_b, r_a, r_b, zeta0, f_n_in) = (x[10], x[11], x[12], x[13], x[14], x[15]);
    let mut o = [0.0; PARITY_OUT];
    o[0] = normal_force(&law, dx, dvx);
    let mut z = zeta0;
    o[1] = tangential_force(&law, mu, f_n_in, dvz, &mut z, dt);
    o[2] = z;
    let mut z = zeta0;
    if let Some((f, nx, nz)) =
        grain_contact(&law, mu, dt, dx, dz, dvx, dvz, w_a, w_b, r_a, r_b, &mut z)
    {
        o[3..8].copy_from_slice(&[1.0, f.f_n, f.f_s, nx, nz]);
    }
    o[8] = z;
    let mut z = zeta0;
    if let Some(f) = wall_contact(&law, mu, dt, dx, dvx, dvz, w_a, r_a, &mut z) {
        o[9..12].copy_from_slice(&[1.0, f.f_n, f.f_s]);
    }
    o[12] = z;
    let (v, a) = ([dvx, dvz, w_a], [w_b, f_n_in, zeta0]);
    let p = predicted(dx, dz, v, a, r_a, dt);
    // The kernel's order: x, z, vx, vz, ω, R.
    o[13..19].copy_from_slice(&p);
    let a_new = [dx, dz, r_b];
    for d in 0..3 {
        o[19 + d] = correct(v[d], a[d], a_new[d], dt);
    }
    o
}

/// The table of inputs: the paper's law at the paper's dt around a contact of two 0.1 cm
/// grains — overlapping, just touching (ξ = 0), grazing (ξ ~ 1e-13 cm), separating fast enough
/// that the damped normal force clamps to 0, coincident centres, sliding below and at the
/// Coulomb cap with ζ loading and unloading, ζ = 0 with v_s = 0 — then 2 000 cases drawn from a
/// fixed-seed generator over wide ranges; all of it under each of the three cap rules
/// (`CapRule::ALL`, in that order).
pub fn cases() -> Vec<[f64; PARITY_IN]> {
    // k_n, k_s, γ_n, γ_s for m_ave = ρπR², R = 0.1 cm, ρ = 2.5 g/cm², t_coll = 1e-4 s, e = 0.9.
    let law = ContactLaw::from_collision(2.5 * std::f64::consts::PI * 0.01, 1e-4, 0.9);
    let base = |mu: f64, dx: f64, dz: f64, dvx: f64, dvz: f64, zeta: f64, f_n: f64| {
        [
            law.k_n,
            law.k_s,
            law.gamma_n,
            law.gamma_s,
            mu,
            5e-6,
            dx,
            dz,
            dvx,
            dvz,
            3.0,
            -2.0,
            0.1,
            0.1,
            zeta,
            f_n,
            0.0,
        ]
    };
    let mut out = vec![
        base(0.5, 0.19, 0.01, 1.0, 0.5, 0.0, 100.0), // overlapping
        base(0.5, 0.2, 0.0, 1.0, 0.5, 0.0, 100.0),   // exactly touching: no contact
        base(0.5, 0.2 - 1e-13, 0.0, 0.0, 0.0, 0.0, 1e-3), // grazing
        base(0.5, 0.199, 0.0, -1e4, 0.5, 0.0, 100.0), // separating: f_n clamps to 0
        base(0.5, 0.0, 0.0, 1.0, 1.0, 0.0, 100.0),   // coincident centres
        base(0.5, 0.19, 0.0, 0.0, 2.0, 1e-9, 100.0), // below the cap, loading
        base(0.5, 0.19, 0.0, 0.0, 2.0, 1.0, 100.0),  // at the cap, pushed further
        base(0.5, 0.19, 0.0, 0.0, -2.0, 1.0, 100.0), // at the cap, unloading
        base(0.5, 0.19, 0.0, 0.0, 0.0, 0.0, 0.0),    // ζ = 0, v_s = 0
        base(0.0, 0.19, 0.02, 0.3, -0.7, -1e-4, 50.0), // frictionless
        base(0.8, 0.05, 0.0, 2.0, 0.1, 2e-4, 1e4),   // a wall at gap 0.05 < R
    ];
    // A fixed-seed xorshift, so the table is the same on every machine.
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for _ in 0..2000 {
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * next();
        out.push([
            law.k_n * u(0.1, 10.0),
            law.k_s * u(0.1, 10.0),
            law.gamma_n * u(0.0, 10.0),
            law.gamma_s * u(0.0, 10.0),
            u(0.0, 1.0),
            u(1e-7, 1e-5),
            u(-0.25, 0.25),
            u(-0.25, 0.25),
            u(-50.0, 50.0),
            u(-50.0, 50.0),
            u(-500.0, 500.0),
            u(-500.0, 500.0),
            u(0.05, 0.15),
            u(0.05, 0.15),
            u(-1e-3, 1e-3),
            u(0.0, 1e5),
            0.0,
        ]);
    }
    // The whole table again under each other cap rule (they differ at the cap only).
    let n = out.len();
    for rule in &CapRule::ALL[1..] {
        for i in 0..n {
            let mut c = out[i];
            c[16] = rule.code() as f64;
            out.push(c);
        }
    }
    out
}

/// Evaluates `parity_contact` on GPU 0 for `cases`.
pub fn evaluate_on_gpu(cases: &[[f64; PARITY_IN]]) -> Result<Vec<[f64; PARITY_OUT]>, String> {
    crate::device_available()?;
    let e = |e: cudarc::driver::DriverError| format!("{e:?}");
    let ctx = CudaContext::new(0).map_err(e)?;
    let stream = ctx.default_stream();
    let (major, minor) = ctx.compute_capability().map_err(e)?;
    let ptx =
        compile_ptx("compute_90").or_else(|_| compile_ptx(&format!("compute_{major}{minor}")))?;
    let module = ctx
        .load_module(cudarc::nvrtc::Ptx::from_src(ptx))
        .map_err(e)?;
    let f = module.load_function("parity_contact").map_err(e)?;
    let flat: Vec<f64> = cases.iter().flatten().copied().collect();
    let input = stream.clone_htod(&flat).map_err(e)?;
    let mut output = stream
        .alloc_zeros::<f64>(cases.len() * PARITY_OUT)
        .map_err(e)?;
    let n = cases.len() as i32;
    let mut b = stream.launch_builder(&f);
    b.arg(&n).arg(&input).arg(&mut output);
    let cfg = LaunchConfig {
        grid_dim: ((cases.len() as u32).div_ceil(128).max(1), 1, 1),
        block_dim: (128, 1, 1),
        shared_mem_bytes: 0,
    };
    // SAFETY: the arguments match parity_contact(int, const double*, double*); `input` holds
    // n × PARITY_IN doubles and `output` n × PARITY_OUT.
    unsafe { b.launch(cfg) }.map_err(e)?;
    let host = stream.clone_dtoh(&output).map_err(e)?;
    Ok(host
        .chunks_exact(PARITY_OUT)
        .map(|c| {
            let mut o = [0.0; PARITY_OUT];
            o.copy_from_slice(c);
            o
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The table holds every case the doc names, and the CPU reference sees them as such.
    #[test]
    fn the_table_covers_its_cases() {
        let c = cases();
        let r: Vec<[f64; PARITY_OUT]> = c.iter().map(reference).collect();
        assert_eq!(r[0][3], 1.0, "overlapping: a contact");
        assert_eq!(r[1][3], 0.0, "touching: none");
        assert_eq!(r[2][3], 1.0, "grazing: a contact");
        assert_eq!(r[3][4], 0.0, "separating fast: f_n clamped to 0");
        assert_eq!(r[4][3], 0.0, "coincident centres: none");
        let coulomb = 0.5 * 100.0;
        assert!(r[6][1].abs() == coulomb, "at the cap: |f_s| = μ f_n");
        assert!(r[7][2] < 1.0, "unloading from the cap shrinks ζ");
        assert_eq!(r[8][1], 0.0, "ζ = 0, v_s = 0: no tangential force");
        assert_eq!(r[10][9], 1.0, "wall at gap < R: a contact");
        let n = c.len() / CapRule::ALL.len();
        assert_eq!(c[n + 6][16], CapRule::Clamp.code() as f64);
        let k_s = c[6][1];
        assert_eq!(
            r[n + 6][2],
            coulomb / k_s,
            "clamp: ζ clamped to μ f_n / k_s"
        );
        assert_eq!(r[2 * n + 7][2], 1.0, "freeze: ζ does not unload at the cap");
        assert!(
            r[2 * n + 5][2] > 1e-9,
            "freeze: ζ still loads below the cap"
        );
        let hits = r.iter().take(n).skip(11).filter(|o| o[3] == 1.0).count();
        assert!(
            hits > 100 && hits < 1900,
            "random cases mix contacts and misses: {hits}"
        );
    }

    /// dem.cu's functions equal silo-dem's, bit for bit, on every case.
    #[test]
    fn kernel_functions_match_the_engine_bitwise() {
        let c = cases();
        let gpu = match evaluate_on_gpu(&c) {
            Ok(g) => g,
            Err(why) => {
                assert!(
                    std::env::var("SILO_REQUIRE_CUDA").as_deref() != Ok("1"),
                    "SILO_REQUIRE_CUDA=1 but the parity kernel cannot run: {why}"
                );
                eprintln!("SKIPPED: per-function CUDA parity needs a GPU ({why})");
                return;
            }
        };
        let names = [
            "normal_force",
            "tangential_force",
            "tangential ζ",
            "grain hit",
            "grain f_n",
            "grain f_s",
            "grain n_x",
            "grain n_z",
            "grain ζ",
            "wall hit",
            "wall f_n",
            "wall f_s",
            "wall ζ",
            "predict x",
            "predict z",
            "predict vx",
            "predict vz",
            "predict ω",
            "radius",
            "correct vx",
            "correct vz",
            "correct ω",
            "-",
            "-",
        ];
        let mut bad = Vec::new();
        for (k, (x, g)) in c.iter().zip(&gpu).enumerate() {
            let r = reference(x);
            for j in 0..PARITY_OUT {
                if r[j].to_bits() != g[j].to_bits() {
                    bad.push(format!(
                        "case {k}, {}: cpu {:e}, gpu {:e}",
                        names[j], r[j], g[j]
                    ));
                }
            }
        }
        assert!(
            bad.is_empty(),
            "{} differences, first: {:?}",
            bad.len(),
            &bad[..bad.len().min(10)]
        );
        eprintln!(
            "per-function parity: {} cases × {PARITY_OUT} outputs bitwise equal",
            c.len()
        );
    }
}
