//! The Janssen fit against synthetic data of known K and α: recovered within the reported
//! errors, errors that are honest (≈ 68 % of draws cover the truth at 1σ), the hydrostatic
//! limit, and clear messages for data that cannot be fitted.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use silo_analysis::fit::{FitOptions, fit_all, janssen};
use silo_analysis::points::PointRow;

const RHO: f64 = 3.23;
const G: f64 = 981.0;
const L: f64 = 20.0;

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let (u, v): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// A synthetic series: `counts` heights (H = N / 20 cm), `seeds` runs each, σ_zz from the law
/// with K, α and relative noise `noise` per run; H and ρ_b with small noise too.
fn series(
    k: f64,
    alpha: f64,
    mu: f64,
    seeds: u64,
    noise: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<PointRow> {
    series_step(k, alpha, mu, seeds, noise, 400, rng)
}

fn series_step(
    k: f64,
    alpha: f64,
    mu: f64,
    seeds: u64,
    noise: f64,
    step: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<PointRow> {
    let mut rows = Vec::new();
    for n in (200..=4000).step_by(step) {
        for seed in 1..=seeds {
            let h = n as f64 / 20.0 * (1.0 + 0.002 * gauss(rng));
            let s = janssen(h, k, alpha, RHO, G, L, mu) * (1.0 + noise * gauss(rng));
            rows.push(PointRow {
                experiment: "synthetic".into(),
                coords: vec![
                    ("grains.count".into(), n as f64),
                    ("seed".into(), seed as f64),
                ],
                seed,
                grains: n,
                width: L,
                friction: mu,
                wall_friction: mu,
                radius_mean: 0.5,
                radius_half_width: 0.1,
                gravity: G,
                base_stress: s,
                column_height: h,
                bulk_density: RHO * (1.0 + 0.001 * gauss(rng)),
                mass: 0.0,
                status: "completed".into(),
                base_stress_samples: 100,
                source: format!("synthetic N={n} seed={seed}"),
                dataset: String::new(),
            });
        }
    }
    rows
}

/// K = 0.46, α = 0.91 (the paper's μ = 0.6 row), 16 seeds with 3 % noise per run: both
/// recovered within 3 reported σ, and the bootstrap error agrees with the covariance error
/// within a factor 2.
#[test]
fn recovers_known_k_and_alpha() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let rows = series(0.46, 0.91, 0.6, 16, 0.03, &mut rng);
    let (fits, errs) = fit_all(
        &rows,
        &FitOptions {
            bootstrap: 200,
            ..Default::default()
        },
    );
    assert!(errs.is_empty(), "{errs:?}");
    let f = &fits[0].free;
    assert!((f.k - 0.46).abs() < 3.0 * f.k_err, "{f:?}");
    assert!((f.alpha - 0.91).abs() < 3.0 * f.alpha_err, "{f:?}");
    assert!(f.k_err < 0.05 && f.alpha_err < 0.05, "{f:?}");
    assert!(
        f.k_err_boot / f.k_err > 0.5 && f.k_err_boot / f.k_err < 2.0,
        "{f:?}"
    );
    assert!(
        f.alpha_err_boot / f.alpha_err > 0.5 && f.alpha_err_boot / f.alpha_err < 2.0,
        "{f:?}"
    );
    assert_eq!(fits[0].points.len(), 10);
    assert_eq!(fits[0].seeds, 16);
    // The α = 1 fit of data with α = 0.91 is worse.
    assert!(fits[0].alpha1.chi2_dof() > f.chi2_dof());
}

/// The paper's design (20 heights, 16 seeds, here 5 % noise per run): over 200 synthetic draws
/// the 1σ intervals cover the true K and α in 68 % ± 8 % of the draws (binomial 2σ for n = 200
/// is ±6.6 %; with the variance scaled by χ²/dof the interval is Student's t with 18 dof, which
/// covers 67 %). With fewer seeds and heights the coverage drops (8 seeds × 10 heights: ~57 %),
/// because the weights themselves are estimated: docs/analysis.md says so.
#[test]
fn errors_are_honest() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (mut ck, mut ca, n) = (0, 0, 200);
    for _ in 0..n {
        let rows = series_step(0.46, 0.91, 0.6, 16, 0.05, 200, &mut rng);
        let (fits, errs) = fit_all(
            &rows,
            &FitOptions {
                bootstrap: 0,
                ..Default::default()
            },
        );
        assert!(errs.is_empty(), "{errs:?}");
        let f = &fits[0].free;
        ck += usize::from((f.k - 0.46).abs() <= f.k_err);
        ca += usize::from((f.alpha - 0.91).abs() <= f.alpha_err);
    }
    let (fk, fa) = (ck as f64 / n as f64, ca as f64 / n as f64);
    assert!((fk - 0.68).abs() < 0.08, "K covered in {fk}");
    assert!((fa - 0.68).abs() < 0.08, "α covered in {fa}");
}

/// Errors are never scaled down (PDG convention, docs/analysis.md): seed pairs placed
/// symmetrically about the law (each height's mean on the curve, χ² ≈ 0) keep the error their
/// per-height standard errors give — the same as when the same scatter falls at random — where
/// scaling by χ²/dof < 1 would report an error near zero.
#[test]
fn errors_are_not_scaled_down_when_chi2_is_small() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noisy = series(0.46, 0.91, 0.6, 4, 0.03, &mut rng);
    let mut exact = noisy.clone();
    for r in &mut exact {
        let h = r.grains as f64 / 20.0;
        let law = janssen(h, 0.46, 0.91, RHO, G, L, 0.6);
        r.column_height = h;
        r.bulk_density = RHO;
        // seeds 1, 2 at ±3 %, seeds 3, 4 at ±1 %: each height's mean is the law itself
        let d = [0.03, -0.03, 0.01, -0.01][(r.seed - 1) as usize];
        r.base_stress = law * (1.0 + d);
    }
    let opts = FitOptions {
        bootstrap: 0,
        ..Default::default()
    };
    let (fe, errs) = fit_all(&exact, &opts);
    assert!(errs.is_empty(), "{errs:?}");
    let f = &fe[0].free;
    assert!(f.chi2_dof() < 1e-6, "{f:?}");
    assert!(
        (f.k - 0.46).abs() < 1e-4 && (f.alpha - 0.91).abs() < 1e-4,
        "{f:?}"
    );
    // The unscaled error of these weights: σ_zz's sem is 1.29 % of the law at every height.
    assert!(
        f.k_err > 1e-3 && f.alpha_err > 1e-4,
        "errors shrunk to {f:?}"
    );
    assert_eq!(silo_analysis::fit::error_scale(0.13, 3), 1.0);
    assert_eq!(silo_analysis::fit::error_scale(4.0, 2), 2.0);
    // The same data with the weights halved (sems × 2 → χ² ÷ 4) are the same fit with errors ×2:
    // the error follows the weights, not the residuals, below χ²/dof = 1.
    let mut wide = exact.clone();
    for r in &mut wide {
        let h = r.grains as f64 / 20.0;
        let law = janssen(h, 0.46, 0.91, RHO, G, L, 0.6);
        r.base_stress = law + 2.0 * (r.base_stress - law);
    }
    let (fw, _) = fit_all(&wide, &opts);
    let w = &fw[0].free;
    assert!((w.k_err / f.k_err - 2.0).abs() < 0.02, "{w:?} vs {f:?}");
}

/// μ_w = 0: σ_zz = ρ_b g H (Pascal); the fit gives α = 1 within its error and leaves K
/// undetermined (NaN), and the α = 1 curve is the hydrostatic line.
#[test]
fn frictionless_column_is_hydrostatic() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let rows = series(0.5, 1.0, 0.0, 8, 0.02, &mut rng);
    let (fits, errs) = fit_all(&rows, &FitOptions::default());
    assert!(errs.is_empty(), "{errs:?}");
    let f = &fits[0];
    assert!(
        (f.free.alpha - 1.0).abs() < 3.0 * f.free.alpha_err && f.free.alpha_err < 0.01,
        "{f:?}"
    );
    assert!(f.free.k.is_nan());
    for p in &f.points {
        assert!((p.model_alpha1 - f.rho_b * G * p.height).abs() < 1e-9 * p.model_alpha1);
    }
}

/// Too few heights, a single seed, identical runs: each gives a message that says what is
/// missing — never a panic or NaN parameters.
#[test]
fn unfittable_data_say_what_is_missing() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let all = series(0.46, 0.91, 0.6, 4, 0.03, &mut rng);
    let two: Vec<PointRow> = all.iter().filter(|r| r.grains <= 600).cloned().collect();
    let (fits, errs) = fit_all(&two, &FitOptions::default());
    assert!(
        fits.is_empty() && errs[0].contains("needs at least 3"),
        "{errs:?}"
    );
    let one_seed: Vec<PointRow> = all.iter().filter(|r| r.seed == 1).cloned().collect();
    let (fits, errs) = fit_all(&one_seed, &FitOptions::default());
    assert!(
        fits.is_empty() && errs[0].contains("single seed"),
        "{errs:?}"
    );
    let mut same = all.clone();
    for r in &mut same {
        r.base_stress = 1000.0 * r.grains as f64;
    }
    let (fits, errs) = fit_all(&same, &FitOptions::default());
    assert!(fits.is_empty() && errs[0].contains("identical"), "{errs:?}");
}

/// A completed run without wall-force samples (its σ_zz is one instantaneous value, not a time
/// mean) is left out of every fit with a note saying why; the others stay.
#[test]
fn runs_without_samples_are_left_out() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut rows = series(0.46, 0.91, 0.6, 2, 0.01, &mut rng);
    let n = rows.len();
    rows[0].base_stress_samples = 0;
    let (kept, notes) = silo_analysis::points::completed(rows);
    assert_eq!(kept.len(), n - 1);
    assert_eq!(notes.len(), 1);
    assert!(notes[0].contains("no wall_forces samples"), "{notes:?}");
}

/// A fig. 6 sweep: widths 10 … 80 cm at 100 grains per cm (H ≈ 99 cm at every width), σ_zz from
/// Janssen's law with α = 1 and K = 0.45 (the paper's fig. 6), 8 seeds with 3 % noise.
fn width_sweep(k: f64, seeds: u64, rng: &mut ChaCha8Rng) -> Vec<PointRow> {
    let mut rows = Vec::new();
    for l in (10..=80).step_by(10) {
        let l = l as f64;
        for seed in 1..=seeds {
            let h = 98.7 * (1.0 + 0.002 * gauss(rng));
            let s = janssen(h, k, 1.0, RHO, G, l, 0.6) * (1.0 + 0.03 * gauss(rng));
            rows.push(PointRow {
                experiment: "paper_fixed_wl".into(),
                coords: vec![("silo.width".into(), l), ("seed".into(), seed as f64)],
                seed,
                grains: (100.0 * l) as usize,
                width: l,
                friction: 0.6,
                wall_friction: 0.6,
                radius_mean: 0.5,
                radius_half_width: 0.1,
                gravity: G,
                base_stress: s,
                column_height: h,
                bulk_density: RHO,
                mass: 0.0,
                status: "completed".into(),
                base_stress_samples: 100,
                source: format!("synthetic L={l} seed={seed}"),
                dataset: String::new(),
            });
        }
    }
    rows
}

/// `silo fit` on a sweep over the width with one column per width (fig. 6) fits over L: the
/// sweep is told apart from a height series given with it, K = 0.45 comes back within 3 of its
/// reported errors (covariance and bootstrap), and a width sweep in which every width also
/// sweeps the height stays a set of Table I series.
#[test]
fn width_sweep_is_fitted_over_the_width() {
    use silo_analysis::fit::{fit_width_sweep, width_sweeps};
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut rows = width_sweep(0.45, 8, &mut rng);
    let heights = series(0.46, 0.91, 0.6, 4, 0.03, &mut rng);
    rows.extend(heights.iter().cloned());
    let opt = FitOptions::default();
    let (sweeps, rest) = width_sweeps(&rows, &opt.axis);
    assert_eq!(sweeps.len(), 1);
    assert_eq!(sweeps[0].len(), 64);
    assert_eq!(rest.len(), heights.len());
    let w = fit_width_sweep(&sweeps[0], &opt).unwrap();
    assert_eq!(w.points.len(), 8);
    assert_eq!((w.seeds, w.runs), (8, 64));
    assert!(
        (w.fit.k - 0.45).abs() < 3.0 * w.fit.k_err,
        "K = {} ± {}",
        w.fit.k,
        w.fit.k_err
    );
    assert!(w.fit.k_err_boot.is_finite() && w.fit.k_err_boot > 0.0);
    assert!((w.fit.k - 0.45).abs() < 3.0 * w.fit.k_err_boot);
    assert!(w.fit.k_err < 0.02, "K error {}", w.fit.k_err);
    assert!((w.mean_height - 98.7).abs() < 0.5);
    // The height series beside it is still a Table I series.
    let (fits, errs) = fit_all(&rest, &opt);
    assert!(errs.is_empty(), "{errs:?}");
    assert_eq!(fits.len(), 1);

    // Three widths that each sweep the grain count: three Table I series, no width sweep.
    let mut grid = Vec::new();
    for l in [20.0, 30.0, 40.0] {
        for mut r in series(0.46, 0.91, 0.6, 3, 0.03, &mut rng) {
            r.width = l;
            r.coords.insert(0, ("silo.width".into(), l));
            grid.push(r);
        }
    }
    let (sweeps, rest) = width_sweeps(&grid, &opt.axis);
    assert!(sweeps.is_empty());
    assert_eq!(rest.len(), grid.len());

    // A single seed per width cannot be weighted: a clear refusal, not a panic.
    let one: Vec<PointRow> = width_sweep(0.45, 1, &mut rng);
    let (sweeps, _) = width_sweeps(&one, &opt.axis);
    let e = fit_width_sweep(&sweeps[0], &opt).unwrap_err().to_string();
    assert!(e.contains("≥ 2 seeds"), "{e}");
}

/// K of each width alone (the α = 1 law inverted at that width's L, H and σ_zz, with the
/// series' ρ_b): the true K at every width when the data follow the law (to 1e-9 without
/// noise; within 3 of its reported error with 3 % noise and 8 seeds); a width whose σ_zz is
/// at or above hydrostatic has none (NaN, never a made-up number).
#[test]
fn each_width_gets_its_own_k() {
    use silo_analysis::fit::{fit_width_sweep, k_of_stress, width_sweeps};
    // Exact: the law itself, inverted.
    for &(l, h, k) in &[(10.0, 100.0, 0.59), (30.0, 98.6, 0.42), (80.0, 98.7, 0.45)] {
        let s = janssen(h, k, 1.0, RHO, G, l, 0.6);
        let got = k_of_stress(s, h, RHO, G, l, 0.6);
        assert!((got - k).abs() < 1e-9, "L = {l}: {got} vs {k}");
    }
    let hydro = RHO * G * 98.7;
    assert!(k_of_stress(hydro * 1.01, 98.7, RHO, G, 20.0, 0.6).is_nan());
    assert!(
        k_of_stress(0.5 * hydro, 98.7, RHO, G, 20.0, 0.0).is_nan(),
        "μ_w = 0: no K"
    );
    // Noisy seeds (3 %, 8 a width): the errors are honest — over 50 sweeps of 8 widths, the
    // true K lies within 1σ of about 65 % of the per-width values and within 2σ of about 91 %
    // (Student's t with 7 degrees of freedom, the sem being estimated from 8 seeds; measured
    // 62 % and 89 %). An error too small by 2 would give about 38 % and 68 %.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let opt = FitOptions {
        bootstrap: 0,
        ..FitOptions::default()
    };
    let (mut within, mut within2, mut n) = (0, 0, 0);
    for _ in 0..50 {
        let rows = width_sweep(0.45, 8, &mut rng);
        let (sweeps, _) = width_sweeps(&rows, &opt.axis);
        let w = fit_width_sweep(&sweeps[0], &opt).unwrap();
        for p in &w.points {
            assert!(
                p.k_alone_err > 0.0,
                "L = {}: error {}",
                p.width,
                p.k_alone_err
            );
            let z = (p.k_alone - 0.45).abs() / p.k_alone_err;
            within += usize::from(z < 1.0);
            within2 += usize::from(z < 2.0);
            n += 1;
        }
    }
    let frac = within as f64 / n as f64;
    assert!((0.55..0.75).contains(&frac), "{within} of {n} within 1σ");
    let frac2 = within2 as f64 / n as f64;
    assert!(frac2 > 0.83, "{within2} of {n} within 2σ");
}
