//! The published fit values of Blanco-Rodríguez & Pérez-Ángel, Phys. Rev. E 97, 012903 (2018):
//! Table I (K and α of the modified Janssen law per series) and fig. 6's α = 1 fit — what the
//! figures draw dashed beside ours and what the reproduction compares with.

/// One published fit: K ± err, α ± err.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PaperFit {
    /// K.
    pub k: f64,
    /// Its quoted error.
    pub k_err: f64,
    /// α.
    pub alpha: f64,
    /// Its quoted error.
    pub alpha_err: f64,
}

const fn fit(k: f64, k_err: f64, alpha: f64, alpha_err: f64) -> PaperFit {
    PaperFit {
        k,
        k_err,
        alpha,
        alpha_err,
    }
}

/// Table I, row by row: (L [cm], μ (= μ_w), R_ave [cm], ΔR [cm]) → the fit. (The reference row
/// L = 20 cm, μ = 0.6, R = 0.5 ± 0.1 cm appears in each block of the paper's table; once here.
/// μ = 0 is hydrostatic, K undetermined: in fig. 3, not in the table.)
const TABLE_I: [((f64, f64, f64, f64), PaperFit); 15] = [
    ((20.0, 0.10, 0.5, 0.1), fit(0.92, 0.01, 1.00, 0.01)),
    ((20.0, 0.15, 0.5, 0.1), fit(0.87, 0.01, 0.99, 0.01)),
    ((20.0, 0.20, 0.5, 0.1), fit(0.86, 0.01, 1.00, 0.01)),
    ((20.0, 0.40, 0.5, 0.1), fit(0.66, 0.01, 0.95, 0.02)),
    ((20.0, 0.60, 0.5, 0.1), fit(0.46, 0.01, 0.91, 0.02)),
    ((20.0, 0.80, 0.5, 0.1), fit(0.39, 0.01, 0.94, 0.03)),
    ((20.0, 0.60, 0.5, 0.2), fit(0.55, 0.02, 0.99, 0.03)),
    ((20.0, 0.60, 0.5, 0.25), fit(0.53, 0.02, 0.95, 0.03)),
    ((20.0, 0.60, 0.5, 0.3), fit(0.49, 0.03, 0.88, 0.05)),
    ((40.0, 0.60, 0.5, 0.1), fit(0.36, 0.01, 0.87, 0.02)),
    ((60.0, 0.60, 0.5, 0.1), fit(0.24, 0.01, 0.80, 0.02)),
    ((80.0, 0.60, 0.5, 0.1), fit(0.16, 0.01, 0.72, 0.02)),
    ((20.0, 0.60, 0.25, 0.05), fit(0.35, 0.02, 0.84, 0.03)),
    ((20.0, 0.60, 0.167, 0.033), fit(0.19, 0.01, 0.71, 0.03)),
    ((20.0, 0.60, 0.125, 0.025), fit(0.17, 0.01, 0.72, 0.02)),
];

/// Fig. 6: silos of L = 10 … 80 cm holding 100 grains per cm of width, Janssen's law with α = 1
/// fitted over L: K = 0.45 ± 0.01 at a mean height of 98.7 cm.
pub const FIG6: PaperFit = fit(0.45, 0.01, 1.0, 0.0);

/// The paper's fit for a series of L [cm], μ_w (= μ in the paper), R_ave and ΔR [cm], if it
/// published one (relative tolerance 2 %, so R_ave = 0.1667 finds the paper's 0.167).
pub fn table_i(
    width: f64,
    wall_friction: f64,
    radius_mean: f64,
    half_width: f64,
) -> Option<PaperFit> {
    let near = |a: f64, b: f64| (a - b).abs() <= 0.02 * b.abs().max(1e-9);
    TABLE_I
        .iter()
        .find(|((l, mu, r, dr), _)| {
            near(width, *l)
                && near(wall_friction, *mu)
                && near(radius_mean, *r)
                && near(half_width, *dr)
        })
        .map(|(_, f)| *f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_found_by_their_parameters() {
        assert_eq!(table_i(20.0, 0.6, 0.5, 0.1).unwrap().k, 0.46);
        assert_eq!(table_i(40.0, 0.6, 0.5, 0.1).unwrap().alpha, 0.87);
        assert_eq!(table_i(20.0, 0.6, 0.25, 0.05).unwrap().k, 0.35);
        assert_eq!(table_i(20.0, 0.6, 1.0 / 6.0, 1.0 / 30.0).unwrap().k, 0.19);
        assert_eq!(table_i(20.0, 0.6, 0.5, 0.25).unwrap().k_err, 0.02);
        assert!(table_i(30.0, 0.6, 0.5, 0.1).is_none());
        assert!(table_i(20.0, 0.5, 0.5, 0.1).is_none());
    }
}
