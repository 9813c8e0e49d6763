//! The grain state exchanged with backends: structure-of-arrays, float64, CGS units.

use serde::{Deserialize, Serialize};

/// Positions, velocities, accelerations and properties of every grain, one `Vec` per field.
///
/// Accelerations are part of the state because the integrator (paper eq. 8) carries a(t)
/// from one step to the next; a state restored with them continues bitwise identically.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct GrainState {
    /// Centre x [cm].
    pub x: Vec<f64>,
    /// Centre z [cm] (up).
    pub z: Vec<f64>,
    /// Rotation angle θ [rad], counter-clockwise.
    pub theta: Vec<f64>,
    /// Velocity x [cm/s].
    pub vx: Vec<f64>,
    /// Velocity z [cm/s].
    pub vz: Vec<f64>,
    /// Angular velocity ω [rad/s].
    pub omega: Vec<f64>,
    /// Acceleration x [cm/s²] at the current time.
    pub ax: Vec<f64>,
    /// Acceleration z [cm/s²] at the current time.
    pub az: Vec<f64>,
    /// Angular acceleration [rad/s²] at the current time.
    pub alpha: Vec<f64>,
    /// Radius R [cm].
    pub radius: Vec<f64>,
    /// Mass m = ρπR² [g].
    pub mass: Vec<f64>,
    /// Moment of inertia I = ½mR² [g·cm²].
    pub inertia: Vec<f64>,
}

impl GrainState {
    /// Number of grains.
    pub fn len(&self) -> usize {
        self.x.len()
    }
    /// Whether there are no grains.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Checks that every field has the same length.
    pub fn validate(&self) -> Result<(), String> {
        let n = self.x.len();
        let lens = [
            ("z", self.z.len()),
            ("theta", self.theta.len()),
            ("vx", self.vx.len()),
            ("vz", self.vz.len()),
            ("omega", self.omega.len()),
            ("ax", self.ax.len()),
            ("az", self.az.len()),
            ("alpha", self.alpha.len()),
            ("radius", self.radius.len()),
            ("mass", self.mass.len()),
            ("inertia", self.inertia.len()),
        ];
        for (name, len) in lens {
            if len != n {
                return Err(format!("field `{name}` has {len} entries, `x` has {n}"));
            }
        }
        Ok(())
    }

    /// Total mass [g].
    pub fn total_mass(&self) -> f64 {
        self.mass.iter().sum()
    }

    /// Kinetic energy, translational plus rotational, Σ ½mv² + ½Iω² [erg], summed in index order.
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for i in 0..self.len() {
            e += 0.5 * self.mass[i] * (self.vx[i] * self.vx[i] + self.vz[i] * self.vz[i])
                + 0.5 * self.inertia[i] * self.omega[i] * self.omega[i];
        }
        e
    }
}

/// Tangential contact history ζ, in a backend-neutral form (for checkpoints and transfers).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ContactHistory {
    /// Grain–grain springs: (i, j, ζ_ij [cm]) for i < j; ζ is the same seen from either side.
    pub pairs: Vec<(u32, u32, f64)>,
    /// Grain–wall springs: (grain, wall index 0 = left, 1 = right, 2 = base, ζ [cm]).
    pub walls: Vec<(u32, u8, f64)>,
}

/// The time-dependent boundary: where the base is and how it moves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaseMotion {
    /// Base height at the reference step [cm].
    pub z0: f64,
    /// Base velocity [cm/s].
    pub velocity: f64,
    /// Step count at which the base was at `z0`.
    pub step0: u64,
}

impl BaseMotion {
    /// A base at rest at height `z`.
    pub fn at_rest(z: f64, step: u64) -> BaseMotion {
        BaseMotion {
            z0: z,
            velocity: 0.0,
            step0: step,
        }
    }
    /// Base height at `step` [cm]: z0 + v·(step − step0)·dt, computed from the reference so
    /// that it follows v·t without accumulating round-off.
    #[inline]
    pub fn height(&self, step: u64, dt: f64) -> f64 {
        self.z0 + self.velocity * ((step - self.step0) as f64 * dt)
    }
}

/// Everything a backend holds that defines the simulation at one instant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Steps taken since the start.
    pub step: u64,
    /// Simulated time [s].
    pub time: f64,
    /// Base motion.
    pub base: BaseMotion,
    /// Grain state.
    pub grains: GrainState,
    /// Contact history.
    pub history: ContactHistory,
}

impl Snapshot {
    /// The checks every backend makes before uploading this snapshot for a model whose
    /// largest radius is `radius_max` [cm] (one definition, called by the CPU backend and the
    /// CUDA ensemble): consistent lengths, positive radii, masses and inertias, no radius
    /// above the model's maximum (the neighbour grid is sized by it).
    pub fn check_upload(&self, radius_max: f64) -> crate::Result<()> {
        use crate::DemError;
        let g = &self.grains;
        g.validate().map_err(DemError::StateMismatch)?;
        for i in 0..g.len() {
            if !(g.radius[i] > 0.0 && g.mass[i] > 0.0 && g.inertia[i] > 0.0) {
                return Err(DemError::StateMismatch(format!(
                    "grain {i} has a non-positive radius, mass or inertia"
                )));
            }
            if g.radius[i].is_nan() || g.radius[i] > radius_max * (1.0 + 1e-12) {
                return Err(DemError::StateMismatch(format!(
                    "grain {i} has radius {} cm, above the model's maximum {} cm",
                    g.radius[i], radius_max
                )));
            }
        }
        Ok(())
    }
}

impl ContactHistory {
    /// Places this history into a backend's contact slots for `n` grains (one definition for
    /// every backend): `pair(i, j, ζ)` stores ζ in grain i's slot for partner j and says
    /// whether j is in i's list (each pair is stored both ways); `wall(i, w, ζ)` stores a wall
    /// contact's ζ. A pair not in contact, or an index out of range, is an error: the history
    /// belongs to another state.
    pub fn place(
        &self,
        n: usize,
        mut pair: impl FnMut(usize, usize, f64) -> bool,
        mut wall: impl FnMut(usize, usize, f64),
    ) -> crate::Result<()> {
        use crate::DemError;
        for &(i, j, z) in &self.pairs {
            let (i, j) = (i as usize, j as usize);
            if i >= n || j >= n || !pair(i, j, z) || !pair(j, i, z) {
                return Err(DemError::StateMismatch(format!(
                    "contact history names the pair ({i}, {j}), which is not in contact"
                )));
            }
        }
        for &(i, w, z) in &self.walls {
            if i as usize >= n || w > 2 {
                return Err(DemError::StateMismatch(format!(
                    "wall history names grain {i}, wall {w}"
                )));
            }
            wall(i as usize, w as usize, z);
        }
        Ok(())
    }
}
