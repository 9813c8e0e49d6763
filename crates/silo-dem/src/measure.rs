//! Measurements (paper §II, §IV): wall and base force sums, kinetic energy, column height, the
//! coarse-grained stress tensor (eq. 9), wall stress profiles, wall contact forces for
//! P(F/⟨F⟩), and the six-fold order ψ6. Computed from a [`ContactFrame`] — the contact forces
//! of one force evaluation — in a fixed order, so results do not depend on threads.
//!
//! Sign conventions: every wall force is the force the wall exerts on the grains. Normal
//! components are ≥ 0 (pushing into the silo); the tangential component of a side wall is its
//! z-component (positive = the wall carries weight), that of the base its x-component.
//! Stresses are compressive-positive; in 2D a stress is a force per length [dyn/cm].

use crate::contact::{ContactForce, Wall};
use crate::neighbor::SLOTS;
use serde::{Deserialize, Serialize};
use silo_plan::StressAssignment;

/// The contact forces of one force evaluation, borrowed from a backend.
#[derive(Debug, Clone, Copy)]
pub struct ContactFrame<'a> {
    /// Silo width L [cm].
    pub width: f64,
    /// Base height at this evaluation [cm].
    pub base_z: f64,
    /// Grain centres (x, z) [cm].
    pub pos: &'a [[f64; 2]],
    /// Radii [cm].
    pub radius: &'a [f64],
    /// Neighbour ids, `SLOTS` per grain.
    pub ids: &'a [u32],
    /// Valid slots per grain.
    pub len: &'a [u32],
    /// Force on the grain from each slot's partner (F_x, F_z) [dyn]; (0, 0) when not touching.
    pub slot_force: &'a [[f64; 2]],
    /// Wall contact forces per grain, in [`Wall::ALL`] order; zero when not touching.
    pub wall_force: &'a [[ContactForce; 3]],
}

/// The partner of a contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Partner {
    /// Another grain, by index.
    Grain(u32),
    /// A wall (left, right or base).
    Wall(u8),
}

/// One contact, listed once.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactRecord {
    /// Grain α (for a pair, the lower index).
    pub grain: u32,
    /// Partner β.
    pub partner: Partner,
    /// Centre of α [cm].
    pub centre: [f64; 2],
    /// Contact point [cm].
    pub point: [f64; 2],
    /// Force on α from β (F_x, F_z) [dyn].
    pub force: [f64; 2],
    /// Branch vector b = r_α − r_β; for a wall, b = 2(r_α − r_contact) (a mirror grain) [cm].
    pub branch: [f64; 2],
}

impl ContactFrame<'_> {
    /// Every contact with a non-zero force, pairs once (lower index first) then walls, in
    /// grain order.
    pub fn contacts(&self) -> Vec<ContactRecord> {
        let mut out = Vec::new();
        for i in 0..self.pos.len() {
            let p = self.pos[i];
            let l = self.len[i] as usize;
            for s in 0..l {
                let j = self.ids[i * SLOTS + s];
                let f = self.slot_force[i * SLOTS + s];
                if (j as usize) < i || (f[0] == 0.0 && f[1] == 0.0) {
                    continue;
                }
                let q = self.pos[j as usize];
                let b = [p[0] - q[0], p[1] - q[1]];
                let d = (b[0] * b[0] + b[1] * b[1]).sqrt(); // not hypot: the GPU must match it bitwise
                let (ri, rj) = (self.radius[i], self.radius[j as usize]);
                let xi = ri + rj - d;
                let reach = ri - 0.5 * xi; // centre of α to the middle of the overlap
                let point = [p[0] - b[0] / d * reach, p[1] - b[1] / d * reach];
                out.push(ContactRecord {
                    grain: i as u32,
                    partner: Partner::Grain(j),
                    centre: p,
                    point,
                    force: f,
                    branch: b,
                });
            }
            for w in Wall::ALL {
                let c = self.wall_force[i][w as usize];
                if c.f_n == 0.0 && c.f_s == 0.0 {
                    continue;
                }
                let point = match w {
                    Wall::Left => [0.0, p[1]],
                    Wall::Right => [self.width, p[1]],
                    Wall::Base => [p[0], self.base_z],
                };
                let (fx, fz) = crate::contact::wall_force_vector(w, c);
                let branch = [2.0 * (p[0] - point[0]), 2.0 * (p[1] - point[1])];
                out.push(ContactRecord {
                    grain: i as u32,
                    partner: Partner::Wall(w as u8),
                    centre: p,
                    point,
                    force: [fx, fz],
                    branch,
                });
            }
        }
        out
    }

    /// Sum of the wall forces on the grains, per wall.
    pub fn wall_forces(&self) -> WallForces {
        let mut w = WallForces::default();
        for c in self.wall_force {
            w.left_normal += c[0].f_n;
            w.left_tangential += -c[0].f_s;
            w.right_normal += c[1].f_n;
            w.right_tangential += c[1].f_s;
            w.base_normal += c[2].f_n;
            w.base_tangential += c[2].f_s;
        }
        w
    }

    /// Column height: top of the highest grain above the base, max(z + R) − z_b [cm].
    pub fn column_height(&self) -> f64 {
        let top = self
            .pos
            .iter()
            .zip(self.radius)
            .map(|(p, r)| p[1] + r)
            .fold(f64::NEG_INFINITY, f64::max);
        (top - self.base_z).max(0.0)
    }
}

/// Mean height of the column's upper envelope above the base `base_z` [cm].
///
/// The width `[0, L]` is cut into `n = max(1, ⌊L / 2R̄⌋)` equal columns, about one mean
/// diameter 2R̄ wide (R̄ the mean radius of the grains). In each column that holds a grain
/// centre, the envelope is the top of its highest grain, max(z + R); the result is the mean
/// over those columns, minus `base_z`. Unlike max(z + R) over all grains it does not count the
/// one grain that sticks out of the surface, so ρ_b = Σm / (L H) is the density of the packing
/// (the paper's "area of the final granular column", §IV). 0 when there are no grains.
pub fn envelope_height(grains: &crate::GrainState, width: f64, base_z: f64) -> f64 {
    let n = grains.len();
    if n == 0 || width.is_nan() || width <= 0.0 {
        return 0.0;
    }
    let r_mean = grains.radius.iter().sum::<f64>() / n as f64;
    let cols = ((width / (2.0 * r_mean)).floor() as usize).clamp(1, 1_000_000);
    let mut top = vec![f64::NEG_INFINITY; cols];
    for i in 0..n {
        let c = ((grains.x[i] / width * cols as f64).floor().max(0.0) as usize).min(cols - 1);
        top[c] = top[c].max(grains.z[i] + grains.radius[i]);
    }
    let filled: Vec<f64> = top.into_iter().filter(|t| t.is_finite()).collect();
    if filled.is_empty() {
        return 0.0;
    }
    (filled.iter().sum::<f64>() / filled.len() as f64 - base_z).max(0.0)
}

/// Force sums on the walls (forces exerted by each wall on the grains) [dyn].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WallForces {
    /// Left wall, normal (x-component, ≥ 0).
    pub left_normal: f64,
    /// Left wall, tangential (z-component; > 0 carries weight).
    pub left_tangential: f64,
    /// Right wall, normal (−x-component, ≥ 0).
    pub right_normal: f64,
    /// Right wall, tangential (z-component).
    pub right_tangential: f64,
    /// Base, normal (z-component, ≥ 0).
    pub base_normal: f64,
    /// Base, tangential (x-component).
    pub base_tangential: f64,
}

/// Stress tensor on a grid of square cells of side L / cells_across, rows counted up from the
/// base; cell (i, j) spans x ∈ [i h, (i+1) h), z − z_b ∈ [j h, (j+1) h).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StressField {
    /// Cells across the width.
    pub cells_across: usize,
    /// Rows of cells.
    pub rows: usize,
    /// Cell side h [cm].
    pub cell: f64,
    /// Base height the rows are counted from [cm].
    pub base_z: f64,
    /// σ_xx per cell, row-major (row j, column i at j·cells_across + i) [dyn/cm].
    pub sxx: Vec<f64>,
    /// σ_xz [dyn/cm].
    pub sxz: Vec<f64>,
    /// σ_zx [dyn/cm].
    pub szx: Vec<f64>,
    /// σ_zz [dyn/cm].
    pub szz: Vec<f64>,
}

impl StressField {
    /// σ_ij = (1/A) Σ_c F_i b_j over the contacts of each cell (eq. 9), with F the force on α
    /// and b = r_α − r_β, so compression is positive. Rows cover the column up to its top.
    pub fn compute(
        contacts: &[ContactRecord],
        width: f64,
        base_z: f64,
        height: f64,
        cells_across: usize,
        assignment: StressAssignment,
    ) -> StressField {
        let nc = cells_across.max(1);
        let h = width / nc as f64;
        let rows = ((height / h).ceil() as usize).max(1);
        let mut f = StressField {
            cells_across: nc,
            rows,
            cell: h,
            base_z,
            sxx: vec![0.0; nc * rows],
            sxz: vec![0.0; nc * rows],
            szx: vec![0.0; nc * rows],
            szz: vec![0.0; nc * rows],
        };
        let area = h * h;
        let mut cuts = Vec::new();
        // Cells are half-open, except that the right wall (x = L) and the top belong to the
        // last column and row.
        let cell_of = |x: f64, z: f64| -> Option<usize> {
            let (mut cx, mut cz) = ((x / h).floor(), ((z - base_z) / h).floor());
            if x == width {
                cx = nc as f64 - 1.0;
            }
            if z - base_z == rows as f64 * h {
                cz = rows as f64 - 1.0;
            }
            if cx < 0.0 || cz < 0.0 || cx >= nc as f64 || cz >= rows as f64 {
                None
            } else {
                Some(cz as usize * nc + cx as usize)
            }
        };
        for c in contacts {
            let (fv, b) = (c.force, c.branch);
            let mut add = |cell: usize, w: f64| {
                let s = w / area;
                f.sxx[cell] += s * fv[0] * b[0];
                f.sxz[cell] += s * fv[0] * b[1];
                f.szx[cell] += s * fv[1] * b[0];
                f.szz[cell] += s * fv[1] * b[1];
            };
            match assignment {
                StressAssignment::ContactPoint => {
                    if let Some(cell) = cell_of(c.point[0], c.point[1]) {
                        add(cell, 1.0);
                    }
                }
                StressAssignment::Branch => {
                    split_branch(c.centre, b, h, base_z, &mut cuts, &mut |x, z, w| {
                        if let Some(cell) = cell_of(x, z) {
                            add(cell, w);
                        }
                    });
                }
            }
        }
        f
    }

    /// Σ over cells of σ·A, per component (xx, xz, zx, zz) [dyn·cm].
    pub fn integral(&self) -> [f64; 4] {
        let a = self.cell * self.cell;
        let sum = |v: &[f64]| v.iter().sum::<f64>() * a;
        [
            sum(&self.sxx),
            sum(&self.sxz),
            sum(&self.szx),
            sum(&self.szz),
        ]
    }
}

/// Splits the branch from `centre` to `centre − b` at every cell line (x = k h and
/// z = base_z + k h) and calls `visit(mid_x, mid_z, fraction)` for each piece; the fractions
/// sum to 1. `cuts` is scratch space.
fn split_branch(
    centre: [f64; 2],
    b: [f64; 2],
    h: f64,
    base_z: f64,
    cuts: &mut Vec<f64>,
    visit: &mut dyn FnMut(f64, f64, f64),
) {
    cuts.clear();
    cuts.push(0.0);
    cuts.push(1.0);
    for (axis, origin) in [(0usize, 0.0), (1usize, base_z)] {
        let (p0, d) = (centre[axis] - origin, -b[axis]);
        if d == 0.0 {
            continue;
        }
        let (lo, hi) = if d > 0.0 { (p0, p0 + d) } else { (p0 + d, p0) };
        let mut k = (lo / h).floor() + 1.0;
        while k * h < hi {
            let t = (k * h - p0) / d;
            if t > 0.0 && t < 1.0 {
                cuts.push(t);
            }
            k += 1.0;
        }
    }
    cuts.sort_unstable_by(f64::total_cmp);
    for w in cuts.windows(2) {
        let (t0, t1) = (w[0], w[1]);
        if t1 > t0 {
            let tm = 0.5 * (t0 + t1);
            visit(centre[0] - tm * b[0], centre[1] - tm * b[1], t1 - t0);
        }
    }
}

/// Wall stress profile: force per unit height on each wall in bins above the base.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WallProfile {
    /// Bin height [cm].
    pub bin: f64,
    /// Left wall normal stress per bin [dyn/cm].
    pub left_normal: Vec<f64>,
    /// Left wall tangential (z) stress per bin [dyn/cm].
    pub left_tangential: Vec<f64>,
    /// Right wall normal stress per bin [dyn/cm].
    pub right_normal: Vec<f64>,
    /// Right wall tangential (z) stress per bin [dyn/cm].
    pub right_tangential: Vec<f64>,
}

/// One wall contact, for force distributions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WallContact {
    /// 0 = left, 1 = right, 2 = base.
    pub wall: u8,
    /// Contact height above the base (side walls) or x position (base) [cm].
    pub position: f64,
    /// Normal force [dyn], ≥ 0.
    pub normal: f64,
    /// Tangential force [dyn] (z-component on side walls, x on the base).
    pub tangential: f64,
}

/// Six-fold bond-orientational order of grain–grain contact directions θ_c.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Psi6 {
    /// Global |⟨e^{6iθ_c}⟩| over all contacts.
    pub global: f64,
    /// Mean over grains with ≥ 2 contacts of |⟨e^{6iθ_c}⟩| over that grain's contacts.
    pub local: f64,
    /// Number of grain–grain contacts.
    pub contacts: usize,
}

impl WallProfile {
    /// Bins the side-wall contacts of `contacts` by height above the base and divides the
    /// force sums by the bin height: σ_n(z), σ_t(z) [dyn/cm]. Bins cover `height`.
    pub fn compute(contacts: &[ContactRecord], base_z: f64, height: f64, bin: f64) -> WallProfile {
        let nb = ((height / bin).ceil() as usize).max(1);
        let mut p = WallProfile {
            bin,
            left_normal: vec![0.0; nb],
            left_tangential: vec![0.0; nb],
            right_normal: vec![0.0; nb],
            right_tangential: vec![0.0; nb],
        };
        for c in contacts {
            let Partner::Wall(w) = c.partner else {
                continue;
            };
            let k = ((c.point[1] - base_z) / bin).floor();
            if !(k >= 0.0 && k < nb as f64) {
                continue;
            }
            let k = k as usize;
            match w {
                0 => {
                    p.left_normal[k] += c.force[0] / bin;
                    p.left_tangential[k] += c.force[1] / bin;
                }
                1 => {
                    p.right_normal[k] += -c.force[0] / bin;
                    p.right_tangential[k] += c.force[1] / bin;
                }
                _ => {}
            }
        }
        p
    }
}

/// All wall contacts of `contacts`, with the signs of [`WallForces`].
pub fn wall_contacts(contacts: &[ContactRecord], base_z: f64) -> Vec<WallContact> {
    contacts
        .iter()
        .filter_map(|c| match c.partner {
            Partner::Wall(0) => Some(WallContact {
                wall: 0,
                position: c.point[1] - base_z,
                normal: c.force[0],
                tangential: c.force[1],
            }),
            Partner::Wall(1) => Some(WallContact {
                wall: 1,
                position: c.point[1] - base_z,
                normal: -c.force[0],
                tangential: c.force[1],
            }),
            Partner::Wall(_) => Some(WallContact {
                wall: 2,
                position: c.point[0],
                normal: c.force[1],
                tangential: c.force[0],
            }),
            Partner::Grain(_) => None,
        })
        .collect()
}

impl Psi6 {
    /// ψ6 from the grain–grain contacts; θ_c is the direction of the branch vector.
    pub fn compute(contacts: &[ContactRecord], grains: usize) -> Psi6 {
        let (mut re, mut im, mut count) = (0.0, 0.0, 0usize);
        let mut per = vec![(0.0f64, 0.0f64, 0u32); grains];
        for c in contacts {
            let Partner::Grain(j) = c.partner else {
                continue;
            };
            let th = 6.0 * c.branch[1].atan2(c.branch[0]);
            let (s, co) = th.sin_cos();
            re += co;
            im += s;
            count += 1;
            for g in [c.grain as usize, j as usize] {
                // e^{6iθ} is the same for b and −b (6π is a multiple of 2π).
                per[g].0 += co;
                per[g].1 += s;
                per[g].2 += 1;
            }
        }
        let global = if count > 0 {
            re.hypot(im) / count as f64
        } else {
            0.0
        };
        let (mut sum, mut n) = (0.0, 0usize);
        for (r, i, k) in per {
            if k >= 2 {
                sum += r.hypot(i) / k as f64;
                n += 1;
            }
        }
        Psi6 {
            global,
            local: if n > 0 { sum / n as f64 } else { 0.0 },
            contacts: count,
        }
    }
}

/// What to measure besides the always-present scalars.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObserveRequest {
    /// Stress field: cells across the width and assignment rule.
    pub stress: Option<(usize, StressAssignment)>,
    /// Wall profile with this bin height [cm].
    pub wall_profile: Option<f64>,
    /// Per-contact wall forces.
    pub wall_contacts: bool,
    /// ψ6.
    pub psi6: bool,
    /// Also return the full contact list.
    pub contacts: bool,
}

impl ObserveRequest {
    /// Everything, with the paper's 20 cells across and 1 cm wall bins.
    pub fn everything() -> ObserveRequest {
        ObserveRequest {
            stress: Some((20, StressAssignment::Branch)),
            wall_profile: Some(1.0),
            wall_contacts: true,
            psi6: true,
            contacts: true,
        }
    }
}

/// One sample of the simulation's measurable quantities.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Observation {
    /// Step of the force evaluation.
    pub step: u64,
    /// Simulated time [s].
    pub time: f64,
    /// Base height [cm].
    pub base_z: f64,
    /// Force sums on the walls [dyn].
    pub walls: WallForces,
    /// Kinetic energy, translational + rotational [erg].
    pub kinetic_energy: f64,
    /// Column height above the base [cm].
    pub column_height: f64,
    /// Stress field, if requested.
    pub stress: Option<StressField>,
    /// Wall profile, if requested.
    pub wall_profile: Option<WallProfile>,
    /// Wall contacts, if requested.
    pub wall_contacts: Option<Vec<WallContact>>,
    /// ψ6, if requested.
    pub psi6: Option<Psi6>,
    /// Contact list, if requested.
    pub contacts: Option<Vec<ContactRecord>>,
}

impl Observation {
    /// Computes an observation from a frame; `kinetic_energy` comes from the backend.
    pub fn compute(
        frame: &ContactFrame,
        req: &ObserveRequest,
        step: u64,
        time: f64,
        kinetic_energy: f64,
    ) -> Observation {
        let column_height = frame.column_height();
        let needs_contacts = req.stress.is_some()
            || req.wall_profile.is_some()
            || req.wall_contacts
            || req.psi6
            || req.contacts;
        let contacts = if needs_contacts {
            frame.contacts()
        } else {
            Vec::new()
        };
        Observation {
            step,
            time,
            base_z: frame.base_z,
            walls: frame.wall_forces(),
            kinetic_energy,
            column_height,
            stress: req.stress.map(|(n, a)| {
                StressField::compute(&contacts, frame.width, frame.base_z, column_height, n, a)
            }),
            wall_profile: req
                .wall_profile
                .map(|bin| WallProfile::compute(&contacts, frame.base_z, column_height, bin)),
            wall_contacts: req
                .wall_contacts
                .then(|| wall_contacts(&contacts, frame.base_z)),
            psi6: req.psi6.then(|| Psi6::compute(&contacts, frame.pos.len())),
            contacts: req.contacts.then_some(contacts),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three full rows of unit-diameter disks in a 10 cm silo, plus one disk on top: the
    /// envelope is the mean of the column tops, (9·3 + 4)/10 = 3.1 cm above the base (the
    /// highest top, max(z + R), would say 4 cm); a raised base lowers it by as much.
    #[test]
    fn envelope_height_is_the_mean_column_top() {
        let mut g = crate::GrainState::default();
        let mut add = |x: f64, z: f64| {
            g.x.push(x);
            g.z.push(z);
            g.radius.push(0.5);
        };
        for row in 0..3 {
            for c in 0..10 {
                add(0.5 + c as f64, 0.5 + row as f64);
            }
        }
        add(4.5, 3.5);
        // The mean radius is 0.5, so 10 columns of 1 cm: each holds one disk per row.
        assert!((envelope_height(&g, 10.0, 0.0) - 3.1).abs() < 1e-12);
        assert!((envelope_height(&g, 10.0, -0.25) - 3.35).abs() < 1e-12);
        assert_eq!(
            envelope_height(&crate::GrainState::default(), 10.0, 0.0),
            0.0
        );
    }

    /// A branch split at cell lines gives fractions that sum to one and pieces on the segment.
    #[test]
    fn branch_split_fractions_sum_to_one() {
        let mut cuts = Vec::new();
        let mut total = 0.0;
        let mut pieces = 0;
        split_branch(
            [0.95, 2.3],
            [-0.8, 0.6],
            1.0,
            0.0,
            &mut cuts,
            &mut |x, z, w| {
                assert!(x > 0.95 && x < 1.75 && z > 1.7 && z < 2.3);
                total += w;
                pieces += 1;
            },
        );
        assert!((total - 1.0).abs() < 1e-15);
        assert_eq!(pieces, 3); // the branch to (1.75, 1.7) crosses x = 1 and z = 2
    }

    /// Six contacts at 60° spacing are perfectly hexatic; two at 90° give ψ6 = |1 + e^{i3π}|/2 = 0.
    #[test]
    fn psi6_of_known_stars() {
        let rec = |g: u32, j: u32, th: f64| ContactRecord {
            grain: g,
            partner: Partner::Grain(j),
            centre: [0.0; 2],
            point: [0.0; 2],
            force: [1.0, 0.0],
            branch: [th.cos(), th.sin()],
        };
        let hex: Vec<_> = (0..6)
            .map(|k| rec(0, k + 1, 0.3 + k as f64 * std::f64::consts::PI / 3.0))
            .collect();
        assert!((Psi6::compute(&hex, 7).global - 1.0).abs() < 1e-12);
        let cross = vec![rec(0, 1, 0.0), rec(0, 2, std::f64::consts::FRAC_PI_2)];
        assert!(Psi6::compute(&cross, 3).global < 1e-12);
    }
}
