//! Statistics of time series: the standard error of the mean of correlated samples.
//!
//! Successive wall-force samples of a slowly driven column are strongly correlated (lag-1
//! autocorrelation ≈ 0.99 at 200-step sampling), so the naive σ/√n underestimates the error of
//! their mean many times over. [`block_sem`] uses the blocking method of Flyvbjerg & Petersen,
//! J. Chem. Phys. 91, 461 (1989): average neighbouring pairs repeatedly; the naive error of the
//! blocked series grows with the block length until blocks are longer than the correlation
//! time, then stays on a plateau, which is the standard error of the mean.

/// The standard error of the mean of `x` by blocking, and the effective number of independent
/// samples n_eff = s² / sem² (s² the sample variance). The plateau is the first blocking level
/// whose estimate is within one of its own standard errors of the next level's, among levels
/// with at least 8 blocks; when no plateau is reached (a series too short for its correlation
/// time) the largest estimate over those levels is returned, which is a lower bound.
/// Fewer than 2 samples: `None`.
pub fn block_sem(x: &[f64]) -> Option<BlockSem> {
    if x.len() < 2 {
        return None;
    }
    let n0 = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n0;
    let s2 = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n0 - 1.0);
    // (estimate of var(mean), its standard error) per level.
    let mut levels: Vec<(f64, f64)> = Vec::new();
    let mut y: Vec<f64> = x.to_vec();
    while y.len() >= 8 {
        let n = y.len() as f64;
        let m = y.iter().sum::<f64>() / n;
        let var_mean = y.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n * (n - 1.0));
        levels.push((var_mean, var_mean * (2.0 / (n - 1.0)).sqrt()));
        y = y.chunks_exact(2).map(|p| 0.5 * (p[0] + p[1])).collect();
    }
    let (var_mean, plateau) = if levels.is_empty() {
        (s2 / n0, false)
    } else {
        match levels
            .windows(2)
            .find(|w| (w[1].0 - w[0].0).abs() <= w[0].1 && w[1].0 <= w[0].0 + w[0].1)
        {
            Some(w) => (w[0].0.max(w[1].0), true),
            None => (levels.iter().map(|l| l.0).fold(0.0, f64::max), false),
        }
    };
    let sem = var_mean.sqrt();
    Some(BlockSem {
        sem,
        n_eff: if var_mean > 0.0 { s2 / var_mean } else { n0 },
        plateau,
    })
}

/// What [`block_sem`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockSem {
    /// Standard error of the mean.
    pub sem: f64,
    /// Effective number of independent samples, s² / sem².
    pub n_eff: f64,
    /// Whether the blocking estimate reached a plateau (else `sem` is a lower bound).
    pub plateau: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// AR(1), x_t = φ x_{t−1} + ε_t with unit-variance Gaussian ε: the variance of the mean of
    /// n samples is (1/(1−φ²)) (1+φ)/(1−φ) / n for n ≫ 1/(1−φ). Over 40 series of 2^15 samples
    /// with φ = 0.95 the blocking estimate must match it within 15 % on average (the naive σ/√n
    /// is 6.2× too small), and n_eff must be n (1−φ)/(1+φ) within 15 %.
    #[test]
    fn ar1_variance_of_the_mean_is_recovered() {
        let phi: f64 = 0.95;
        let n = 1 << 15;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut gauss = || {
            // Box–Muller.
            let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random::<f64>());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let var_x = 1.0 / (1.0 - phi * phi);
        let want = (var_x * (1.0 + phi) / (1.0 - phi) / n as f64).sqrt();
        let (mut ratio, mut neff, mut naive) = (0.0, 0.0, 0.0);
        let runs = 40;
        for _ in 0..runs {
            let mut x = Vec::with_capacity(n);
            let mut v = gauss() * var_x.sqrt();
            for _ in 0..n {
                v = phi * v + gauss();
                x.push(v);
            }
            let b = block_sem(&x).unwrap();
            assert!(b.plateau);
            ratio += b.sem / want / runs as f64;
            neff += b.n_eff / runs as f64;
            let m = x.iter().sum::<f64>() / n as f64;
            let s2 = x.iter().map(|y| (y - m) * (y - m)).sum::<f64>() / (n - 1) as f64;
            naive += (s2 / n as f64).sqrt() / want / runs as f64;
        }
        assert!((ratio - 1.0).abs() < 0.15, "blocking sem / true = {ratio}");
        let neff_want = n as f64 * (1.0 - phi) / (1.0 + phi);
        assert!(
            (neff / neff_want - 1.0).abs() < 0.15,
            "n_eff {neff} vs {neff_want}"
        );
        assert!(
            naive < 0.2,
            "the naive estimate should be far too small: {naive}"
        );
    }

    /// Independent samples: blocking agrees with σ/√n (within 10 %), n_eff ≈ n.
    #[test]
    fn white_noise_is_left_alone() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let x: Vec<f64> = (0..4096).map(|_| rng.random::<f64>()).collect();
        let b = block_sem(&x).unwrap();
        let want = (1.0f64 / 12.0 / 4096.0).sqrt();
        assert!((b.sem / want - 1.0).abs() < 0.1, "{} vs {want}", b.sem);
        assert!(
            b.n_eff > 0.8 * 4096.0 && b.n_eff < 1.25 * 4096.0,
            "{}",
            b.n_eff
        );
        assert!(block_sem(&[1.0]).is_none());
        let two = block_sem(&[1.0, 3.0]).unwrap();
        assert!((two.sem - 1.0).abs() < 1e-12);
    }
}
