//! Stages (fill, settle, lower the base, custom) and the probes attached to them.

use serde::{Deserialize, Serialize};

/// One stage of the protocol. Stages run in the order of `Plan::stages`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    /// Unique stage name (used by probes, hooks and output tables).
    pub name: String,
    /// What the stage does.
    pub kind: StageKind,
    /// Measurements taken while this stage runs.
    pub probes: Vec<Probe>,
}

impl Stage {
    /// The most steps this stage can take at time step `dt` [s]: a settle stage at its time
    /// limit, a lower or custom stage at its duration, rounded to the nearest step; a fill stage
    /// takes none; an unbounded limit is `u64::MAX / 4`. The engine runs exactly this many
    /// (a settle stage fewer when its condition holds first); the checker and the price use it.
    pub fn max_steps(&self, dt: f64) -> u64 {
        let t = match &self.kind {
            StageKind::Fill(_) => 0.0,
            StageKind::Settle(s) => s.max_time,
            StageKind::Lower(l) => l.duration,
            StageKind::Custom(c) => c.duration,
        };
        if t.is_infinite() && t > 0.0 {
            u64::MAX / 4
        } else if t > 0.0 && dt > 0.0 {
            (t / dt).round() as u64
        } else {
            0
        }
    }
}

/// What a stage does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum StageKind {
    /// Place the grains on a lattice above the base (takes no simulated time).
    Fill(Fill),
    /// Let the grains fall and come to rest on the static base.
    Settle(Settle),
    /// Move the base at constant velocity.
    Lower(Lower),
    /// Run for a fixed time with the base under hook control.
    Custom(Custom),
}

/// Initial lattice kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Lattice {
    /// Hexagonal (triangular) lattice, rows filling upward from the base (paper §III).
    Hex,
}

/// Fill stage: lattice placement and initial velocities.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fill {
    /// Lattice kind.
    pub lattice: Lattice,
    /// Centre spacing as a multiple of the maximum diameter 2(R_ave+ΔR) [-]; must be ≥ 1
    /// (paper: "a little more than one maximum diameter").
    pub spacing_factor: f64,
    /// Initial speed v0, in uniformly random directions [cm/s]; paper: 1.
    pub speed: f64,
}

impl Fill {
    /// The hexagonal lattice's geometry in a silo of `width` for grains of largest radius
    /// `r_max` [cm]: (centre spacing s [cm], grains in an even row, grains in an odd row). Even
    /// rows are centred; odd rows are shifted by s/2 and drop their last grain where it would
    /// touch the right wall. `Err` says why no lattice fits (the engine places none, and
    /// `silo check` reports the same sentence).
    pub fn rows(
        &self,
        width: f64,
        r_max: f64,
        count: usize,
    ) -> Result<(f64, usize, usize), String> {
        if !(self.spacing_factor >= 1.0 && self.spacing_factor.is_finite()) {
            return Err(format!(
                "lattice spacing factor {} is below 1: neighbouring grains of the maximum diameter would overlap",
                self.spacing_factor
            ));
        }
        let s = self.spacing_factor * 2.0 * r_max;
        let usable = width - 2.0 * r_max;
        if usable < 0.0 || usable.is_nan() {
            return Err(format!(
                "silo width {width} cm is smaller than the maximum grain diameter {} cm",
                2.0 * r_max
            ));
        }
        let n_even = (usable / s).floor() as usize + 1;
        let x_even = r_max + 0.5 * (usable - (n_even - 1) as f64 * s);
        let n_odd = if x_even + 0.5 * s + (n_even - 1) as f64 * s <= width - r_max + 1e-12 {
            n_even
        } else {
            n_even - 1
        };
        if n_odd == 0 && count > n_even {
            return Err(format!(
                "the lattice spacing ({s} cm) leaves room for one grain a row and none in the shifted rows: \
                 the silo is too narrow for a hexagonal lattice of two rows"
            ));
        }
        Ok((s, n_even, n_odd))
    }
}

/// Settle stage: run with the base at rest until a condition holds or a time limit passes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Settle {
    /// End when the total kinetic energy falls below this value [erg]; `None`: time only.
    pub kinetic_energy_below: Option<f64>,
    /// Longest simulated time the stage may run [s].
    pub max_time: f64,
    /// The condition is tested every `check_every` steps of the stage (counted from its
    /// start), and only then: probes and hooks never move the step at which the stage ends.
    /// `.silo`: `check every N steps`; default [`Settle::DEFAULT_CHECK_EVERY`].
    #[serde(default = "Settle::default_check_every")]
    pub check_every: u64,
}

impl Settle {
    /// Default condition cadence [steps] (1.3e-3 s at the paper's dt).
    pub const DEFAULT_CHECK_EVERY: u64 = 2000;

    fn default_check_every() -> u64 {
        Self::DEFAULT_CHECK_EVERY
    }
}

/// Lower (or raise) the base at a constant velocity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lower {
    /// Base velocity v_b along z [cm/s]; negative lowers. Paper: −0.001·√(4 g R_ave).
    pub base_velocity: f64,
    /// How long the base moves [s].
    pub duration: f64,
}

/// A stage of fixed duration whose base motion is left to hooks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Custom {
    /// Duration [s].
    pub duration: f64,
    /// Base velocity at the start of the stage [cm/s].
    pub base_velocity: f64,
}

/// A measurement sampled every `every` steps while its stage runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Probe {
    /// What is measured.
    pub kind: ProbeKind,
    /// Sampling cadence in steps (≥ 1).
    pub every: u64,
}

/// Available measurements (paper §II, §IV).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ProbeKind {
    /// Normal and tangential force sums on both walls and the base, kinetic energy, base
    /// position and column height (paper fig. 2).
    WallForces,
    /// Normal and tangential wall stress vs height in bins of `bin` cm (figs. 7, 12).
    WallProfile {
        /// Bin height [cm].
        bin: f64,
    },
    /// Coarse-grained stress tensor on square cells, `cells_across` across the width (eq. 9).
    StressField {
        /// Number of cells across the width; paper: 20.
        cells_across: usize,
        /// How a contact's F⊗b is assigned to cells.
        #[serde(default)]
        assignment: StressAssignment,
    },
    /// Per-contact wall forces for P(F/⟨F⟩) (fig. 10).
    WallForceDistribution,
    /// Six-fold bond-orientational order ψ6 of contact directions.
    Psi6,
    /// Grain snapshot (LAMMPS dump format).
    Snapshot,
}

/// How a contact's dyad F⊗b enters the cells of the stress field.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StressAssignment {
    /// Split the dyad along the branch vector b in proportion to the length of b inside each
    /// cell. Smooth at the grain scale; a wall contact's mirror half lies outside the silo
    /// and is not counted, so cells next to a wall are not inflated. Default.
    #[default]
    Branch,
    /// The whole dyad goes to the cell holding the contact point (eq. 9 read literally).
    /// Aliases at the grain scale when cells are about one grain across.
    ContactPoint,
}

/// Where a hook runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HookPoint {
    /// When a stage starts.
    StageStart,
    /// When a stage ends.
    StageEnd,
    /// Every `every` steps while a stage runs.
    Sample,
}

/// A rhai hook, compiled at check time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hook {
    /// Where it runs.
    pub point: HookPoint,
    /// Only in this stage (`None`: every stage).
    pub stage: Option<String>,
    /// Cadence in steps for `Sample`.
    pub every: u64,
    /// rhai source.
    pub source: String,
    /// `file:line` of the source's first line, for error messages.
    pub origin: String,
}
