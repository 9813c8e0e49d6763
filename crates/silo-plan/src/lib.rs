//! The plan: the typed, checked description of one silo experiment that the engine consumes.
//!
//! This crate is the contract between the language (`silo-lang`) and the engine (`silo-dem`)
//! and depends on no other silo crate. Every value is plain data in one internal unit system,
//! **CGS**: lengths in cm, masses in g, times in s, forces in dyn (g·cm/s²), energies in erg,
//! areal densities in g/cm² (the model is two-dimensional), stiffnesses in g/s² (dyn/cm),
//! damping coefficients in g/s. Angles are radians.
//!
//! The physics follows Blanco-Rodríguez & Pérez-Ángel, Phys. Rev. E 97, 012903 (2018),
//! "the paper" below; equation numbers refer to it.
#![forbid(unsafe_code)]

use serde::{Deserialize, Serialize};

pub mod hook_api;
mod stage;
mod validate;
pub use stage::*;
pub use validate::{CHECKPOINT_BYTES_PER_GRAIN, MAX_GRAINS, RESIDENT_BYTES_PER_GRAIN, Violation};

/// Standard gravity used by the paper, g = 981 cm/s².
pub const STANDARD_GRAVITY: f64 = 981.0;

/// One fully specified experiment (one point of a sweep).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Experiment name, used for output folders.
    pub name: String,
    /// Seed of the portable generator (ChaCha8) that draws radii and initial velocities.
    pub seed: u64,
    /// Container geometry and wall friction.
    pub silo: Silo,
    /// Grain population.
    pub grains: Grains,
    /// Contact law constants.
    pub contact: Contact,
    /// Time integration.
    pub integrator: Integrator,
    /// Neighbour search tuning (no effect on the physics).
    #[serde(default)]
    pub neighbor: Neighbor,
    /// Gravitational acceleration along −z [cm/s²]; default 981 (paper §II).
    pub gravity: f64,
    /// Stages, run in order.
    pub stages: Vec<Stage>,
    /// rhai hooks.
    #[serde(default)]
    pub hooks: Vec<Hook>,
    /// The sweep coordinates of this point: (parameter, value in CGS), empty without a sweep.
    #[serde(default)]
    pub point: Vec<(String, f64)>,
    /// How each coordinate of `point` is written as a typed column of the tables (one entry
    /// per coordinate, same order; empty for plans written before it existed). Not part of the
    /// plan's identity: it describes `point`, it changes no result.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub point_meta: Vec<AxisMeta>,
}

/// The column type of one sweep coordinate (docs/outputs.md, "Sweep axes").
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AxisMeta {
    /// CGS unit of the value, as the tables' `unit` metadata writes it ("" when dimensionless).
    pub unit: String,
    /// Every value on the axis is a whole dimensionless number (a seed, a grain count): an
    /// integer column rather than a float one.
    pub integer: bool,
}

impl Plan {
    /// The column name of sweep coordinate `key` in the tables: for a key the summary has a
    /// column of, that column's name (`grains.count` → `grains`, `grains.friction` →
    /// `friction`, `silo.width` → `width`, `grains.radius` → `radius_mean`, `seed`); otherwise
    /// the key with `.` written `_` (`stage.lower.duration` → `stage_lower_duration`; a `let`
    /// keeps its name), so that SQL and dataframe tools need no quoting.
    pub fn axis_column(key: &str) -> String {
        match key {
            "grains.count" => "grains".into(),
            "grains.friction" => "friction".into(),
            "silo.width" => "width".into(),
            "silo.wall_friction" => "wall_friction".into(),
            "grains.radius" | "grains.radius.mean" => "radius_mean".into(),
            "grains.radius.half_width" => "radius_half_width".into(),
            "gravity" => "gravity".into(),
            other => other.replace(['.', ' ', '-'], "_"),
        }
    }

    /// Whether sweep coordinate `key` is a column of the summary already (`seed`, and the keys
    /// [`Plan::axis_column`] names after a summary column).
    pub fn axis_is_summary_column(key: &str) -> bool {
        matches!(
            key,
            "seed"
                | "grains.count"
                | "grains.friction"
                | "silo.width"
                | "silo.wall_friction"
                | "grains.radius"
                | "grains.radius.mean"
                | "grains.radius.half_width"
                | "gravity"
        )
    }

    /// Whether sweep coordinate `key` is written as an unsigned integer column (`seed` and
    /// `grains.count`, as in the summary) rather than by its [`AxisMeta`].
    pub fn axis_is_count(key: &str) -> bool {
        key == "seed" || key == "grains.count"
    }
}

/// The container: a rectangle of width L, open at the top, with rigid walls at x = 0 and
/// x = L and a flat base that may move vertically.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Silo {
    /// Width L [cm]; paper: 20, 40, 60, 80.
    pub width: f64,
    /// Grain–wall friction coefficient μ_w [-] (walls and base); paper: μ_w = μ.
    pub wall_friction: f64,
    /// Initial height of the base z_b [cm]; default 0.
    pub base_height: f64,
}

/// A polydisperse population of disks, R = R_ave + a·ΔR with a ~ U(−1, 1) (paper §II).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grains {
    /// Number of grains N.
    pub count: usize,
    /// Mean radius R_ave [cm]; paper: 0.5.
    pub radius_mean: f64,
    /// Half-width of the uniform radius distribution ΔR [cm]; paper: 0.1 (0.1…0.3).
    pub radius_half_width: f64,
    /// Areal density ρ [g/cm²]; mass m = ρπR², inertia I = ½mR². Paper: 4.0.
    pub density: f64,
    /// Grain–grain friction coefficient μ [-]; paper: 0.1…0.8.
    pub friction: f64,
}

impl Grains {
    /// Largest possible radius R_ave + ΔR [cm].
    pub fn radius_max(&self) -> f64 {
        self.radius_mean + self.radius_half_width
    }
    /// Largest possible diameter 2(R_ave + ΔR) [cm].
    pub fn max_diameter(&self) -> f64 {
        2.0 * self.radius_max()
    }
    /// Mass of a grain of mean radius, m_ave = ρπR_ave² [g].
    pub fn mass_ave(&self) -> f64 {
        self.density * std::f64::consts::PI * self.radius_mean * self.radius_mean
    }
}

/// Contact-law constants. k_n, k_s, γ_n, γ_s default from (t_coll, e_n) through the paper's
/// eqs. 6–7; each may be overridden.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    /// Nominal collision time t_coll [s]; paper: 1e−4.
    pub t_coll: f64,
    /// Nominal normal restitution e_n [-], in (0, 1]; paper: 0.5.
    pub restitution: f64,
    /// Normal stiffness k_n [g/s²]; default (m_ave/2)(π²/t_coll² + γ_n²/m_ave²) (eq. 7).
    pub k_n: Option<f64>,
    /// Tangential stiffness k_s [g/s²]; default k_s = k_n (eq. 7).
    pub k_s: Option<f64>,
    /// Normal damping γ_n [g/s]; default −m_ave ln(e_n)/t_coll (eq. 6).
    pub gamma_n: Option<f64>,
    /// Tangential damping γ_s [g/s]; default 5γ_n (eq. 6).
    pub gamma_s: Option<f64>,
    /// How the Cundall–Strack spring meets its Coulomb cap (eq. 4); default
    /// [`CapRule::Stop`]. Left out of the serialized plan when it is the default, so a plan
    /// written before the rule existed reads back (and resumes) unchanged.
    #[serde(default, skip_serializing_if = "CapRule::is_default")]
    pub cap: CapRule,
}

/// Particle-steps per second of one CPU thread when nothing is measured (the paper's law, 4 000
/// settled grains; measured on this project's 2-core development machine, docs/performance.md).
/// `silo plan` prices runs with it (or with `silo bench`'s cached measurement).
pub const CPU_RATE_PER_THREAD: f64 = 1.5e7;
/// A lone small silo on one H100 (4 000 grains, docs/performance.md) [particle-steps/s].
pub const GPU_RATE_ALONE: f64 = 5.0e8;
/// The grains of the lone silo [`GPU_RATE_ALONE`] was measured on.
pub const GPU_ALONE_GRAINS: usize = 4000;
/// The least wall time of one step of a lone silo on one H100 [s]: a small silo's step is
/// bound by its launches, not its grains (8 µs for 4 000 to 16 000 grains, docs/performance.md),
/// so a lone point takes at least its steps × this however few grains it has.
pub const GPU_STEP_SECONDS: f64 = GPU_ALONE_GRAINS as f64 / GPU_RATE_ALONE;
/// A full ensemble on one H100 (the reproduction campaign, docs/reproduction.md)
/// [particle-steps/s].
pub const GPU_RATE_ENSEMBLE: f64 = 3.6e9;

/// The most steps of a stage as a price counts them: [`Stage::max_steps`], but 0 for a stage
/// with no time limit (a settle stage that only ends on its condition: no bound to price).
pub fn priced_steps(stage: &Stage, dt: f64) -> u64 {
    match stage.max_steps(dt) {
        n if n >= u64::MAX / 4 => 0,
        n => n,
    }
}

/// Upper bound of a plan's particle-steps: grains × the [`priced_steps`] of each stage.
pub fn particle_steps(plan: &Plan) -> f64 {
    plan.stages
        .iter()
        .map(|s| priced_steps(s, plan.integrator.dt) as f64)
        .sum::<f64>()
        * plan.grains.count as f64
}

/// Upper bounds of the steps (all points) and particle-steps of `plans`, each stage at its
/// [`priced_steps`].
pub fn cost(plans: &[Plan]) -> (u64, f64) {
    let (mut steps, mut psteps) = (0u64, 0.0f64);
    for p in plans {
        let n: u64 = p
            .stages
            .iter()
            .map(|s| priced_steps(s, p.integrator.dt))
            .sum();
        steps = steps.saturating_add(n);
        psteps += n as f64 * p.grains.count as f64;
    }
    (steps, psteps)
}

/// The price of one stage (by name) over a sweep's points, as `silo plan` prints it.
#[derive(Debug, Clone, PartialEq)]
pub struct StageCost {
    /// The stage's name.
    pub name: String,
    /// `fill`, `settle`, `lower` or `custom`.
    pub kind: &'static str,
    /// Steps over all points ([`priced_steps`]).
    pub steps: u64,
    /// Particle-steps over all points.
    pub particle_steps: f64,
    /// Whether that is an upper bound (a settle stage ends on its condition).
    pub upper_bound: bool,
}

/// Per stage (by name, in order), its [`StageCost`] over `plans`.
pub fn stage_costs(plans: &[Plan]) -> Vec<StageCost> {
    let mut out: Vec<StageCost> = Vec::new();
    for p in plans {
        for s in &p.stages {
            let (kind, upper_bound) = match &s.kind {
                StageKind::Fill(_) => ("fill", false),
                StageKind::Settle(_) => ("settle", true),
                StageKind::Lower(_) => ("lower", false),
                StageKind::Custom(_) => ("custom", false),
            };
            let n = priced_steps(s, p.integrator.dt);
            let ps = n as f64 * p.grains.count as f64;
            match out.iter_mut().find(|r| r.name == s.name) {
                Some(r) => {
                    r.steps = r.steps.saturating_add(n);
                    r.particle_steps += ps;
                }
                None => out.push(StageCost {
                    name: s.name.clone(),
                    kind,
                    steps: n,
                    particle_steps: ps,
                    upper_bound,
                }),
            }
        }
    }
    out
}

/// Seconds `plans` take on one GPU at the documented rates: the whole at the ensemble rate,
/// but never less than the longest point alone.
pub fn gpu_seconds(plans: &[Plan]) -> f64 {
    gpu_seconds_at(plans, 1, GPU_RATE_ENSEMBLE, GPU_STEP_SECONDS)
}

/// Seconds `plans` take on `gpus` GPUs at an ensemble rate [particle-steps/s] and a lone step's
/// least wall time `step_seconds` [s]: the points spread by [`partition_by_cost`], each
/// device's share at the ensemble rate but never faster than its slowest point alone (its
/// steps × `step_seconds`, or its particle-steps at the ensemble rate for a point big enough to
/// fill the card); the slowest device's share.
pub fn gpu_seconds_at(plans: &[Plan], gpus: usize, ensemble_rate: f64, step_seconds: f64) -> f64 {
    let ps: Vec<f64> = plans.iter().map(particle_steps).collect();
    let alone: Vec<f64> = plans
        .iter()
        .zip(&ps)
        .map(|(p, &c)| (c / p.grains.count.max(1) as f64 * step_seconds).max(c / ensemble_rate))
        .collect();
    partition_by_cost(&ps, gpus)
        .iter()
        .map(|share| {
            let total: f64 = share.iter().map(|&k| ps[k]).sum();
            let slowest = share.iter().map(|&k| alone[k]).fold(0.0, f64::max);
            (total / ensemble_rate).max(slowest)
        })
        .fold(0.0, f64::max)
}

/// The points of a sweep spread over `devices` GPUs by cost (`costs[k]`: point k's
/// particle-steps, [`particle_steps`]): longest first, each to the device with the least cost so
/// far (the lowest-numbered on a tie), so that the slowest device's share is within the largest
/// point of the best split. Each device's points are in point order; a device may get none
/// (fewer points than devices); `devices` 0 counts as 1. Deterministic: the same costs give the
/// same split.
pub fn partition_by_cost(costs: &[f64], devices: usize) -> Vec<Vec<usize>> {
    let n = devices.max(1);
    let mut order: Vec<usize> = (0..costs.len()).collect();
    order.sort_by(|&a, &b| costs[b].total_cmp(&costs[a]).then(a.cmp(&b)));
    let mut load = vec![0.0f64; n];
    let mut out = vec![Vec::new(); n];
    for k in order {
        let d = (0..n)
            .min_by(|&a, &b| load[a].total_cmp(&load[b]).then(a.cmp(&b)))
            .unwrap_or(0);
        load[d] += costs[k].max(0.0);
        out[d].push(k);
    }
    for v in &mut out {
        v.sort_unstable();
    }
    out
}

/// Earth's standard gravity [cm/s²], the default of `gravity`.
pub const EARTH_GRAVITY: f64 = 981.0;

impl Contact {
    /// The normal stiffness of eq. 7 with this law's restitution and another `t_coll` [g/s²].
    pub fn law_for_t_coll(&self, m_ave: f64, t_coll: f64) -> f64 {
        let c = Contact {
            t_coll,
            k_n: None,
            ..self.clone()
        };
        c.law(m_ave)[0]
    }

    /// The spring–dashpot constants `[k_n, k_s, γ_n, γ_s]` the engine builds for mean mass
    /// `m_ave` = ρπR_ave² [g]: eqs. 6–7 of the paper, γ_n = −m_ave ln(e_n)/t_coll, γ_s = 5γ_n,
    /// k_n = k_s = (m_ave/2)(π²/t_coll² + γ_n²/m_ave²), then each of `k_n`, `k_s`, `gamma_n`,
    /// `gamma_s` that the plan sets replaces its value. The one home of eqs. 6–7: the engine's
    /// `ContactLaw` and the checker's time-step and restitution lints read it.
    pub fn law(&self, m_ave: f64) -> [f64; 4] {
        let gamma_n = -m_ave * self.restitution.ln() / self.t_coll; // eq. 6
        let pi = std::f64::consts::PI;
        let k = 0.5
            * m_ave
            * (pi * pi / (self.t_coll * self.t_coll) + gamma_n * gamma_n / (m_ave * m_ave)); // eq. 7
        [
            self.k_n.unwrap_or(k),
            self.k_s.unwrap_or(k),
            self.gamma_n.unwrap_or(gamma_n),
            self.gamma_s.unwrap_or(5.0 * gamma_n),
        ]
    }
}

/// How the tangential spring ζ meets the Coulomb cap |ζ| = μ f_n / k_s of the paper's eq. 4,
/// ζ = ∫ v_s Θ[μ f_n/k_s − |ζ|] dt. The readings differ only once a contact has reached the
/// cap (docs/model.md, "The Coulomb cap").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CapRule {
    /// At or above the cap ζ stops growing; a slip that shrinks |ζ| is still integrated, so
    /// the spring unloads as soon as sliding reverses. The default.
    #[default]
    Stop,
    /// ζ is integrated, then clamped to |ζ| ≤ μ f_n / k_s (the rule of most DEM codes: PFC,
    /// LAMMPS' `linear_history` up to how it counts the damping term): the spring holds at most the Coulomb
    /// load, and follows the cap down when f_n falls.
    Clamp,
    /// Eq. 4 read literally: at or above the cap ζ does not change at all (Θ = 0), whatever
    /// the direction of the slip, until f_n grows past k_s|ζ|/μ again.
    Freeze,
}

impl CapRule {
    /// Every rule, in the order of [`CapRule::code`].
    pub const ALL: [CapRule; 3] = [CapRule::Stop, CapRule::Clamp, CapRule::Freeze];

    /// The name used in `.silo` files (`contact { cap = clamp }`).
    pub fn name(self) -> &'static str {
        match self {
            CapRule::Stop => "stop",
            CapRule::Clamp => "clamp",
            CapRule::Freeze => "freeze",
        }
    }

    /// The rule of a `.silo` name.
    pub fn from_name(name: &str) -> Option<CapRule> {
        CapRule::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The number the CUDA kernels branch on (0, 1, 2).
    pub fn code(self) -> i32 {
        self as i32
    }

    /// Whether this is the default rule ([`CapRule::Stop`]).
    pub fn is_default(&self) -> bool {
        *self == CapRule::Stop
    }
}

/// Integration settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Integrator {
    /// Time step dt [s]; paper: t_coll/150 = 6.667e−7.
    pub dt: f64,
}

/// Neighbour-search tuning. It changes speed, never the trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Neighbor {
    /// Verlet skin as a fraction of R_ave [-]; default 0.2. The list is rebuilt when a grain
    /// has moved more than half the skin since the last build.
    pub skin_factor: f64,
}

impl Default for Neighbor {
    fn default() -> Self {
        Neighbor { skin_factor: 0.2 }
    }
}

/// The paper's reference material and protocol (§II–III), as a starting point: L = 20 cm,
/// R = 0.5 ± 0.1 cm, ρ = 4 g/cm², μ = μ_w = 0.6, t_coll = 1e−4 s, e_n = 0.5, dt = t_coll/150.
/// Stages: hexagonal fill at 1.05 × max diameter with v0 = 1 cm/s, then settle.
impl Plan {
    /// The paper's parameters for `count` grains, with a fill and a settle stage.
    pub fn paper(count: usize, seed: u64) -> Plan {
        let t_coll = 1e-4;
        Plan {
            name: "paper2018".into(),
            seed,
            silo: Silo {
                width: 20.0,
                wall_friction: 0.6,
                base_height: 0.0,
            },
            grains: Grains {
                count,
                radius_mean: 0.5,
                radius_half_width: 0.1,
                density: 4.0,
                friction: 0.6,
            },
            contact: Contact {
                t_coll,
                restitution: 0.5,
                k_n: None,
                k_s: None,
                gamma_n: None,
                gamma_s: None,
                cap: CapRule::Stop,
            },
            integrator: Integrator { dt: t_coll / 150.0 },
            neighbor: Neighbor::default(),
            gravity: STANDARD_GRAVITY,
            stages: vec![
                Stage {
                    name: "fill".into(),
                    kind: StageKind::Fill(Fill {
                        lattice: Lattice::Hex,
                        spacing_factor: 1.05,
                        speed: 1.0,
                    }),
                    probes: vec![],
                },
                Stage {
                    name: "settle".into(),
                    kind: StageKind::Settle(Settle {
                        kinetic_energy_below: Some(1e-5),
                        max_time: 3.0,
                        check_every: Settle::DEFAULT_CHECK_EVERY,
                    }),
                    probes: vec![],
                },
            ],
            hooks: vec![],
            point: vec![],
            point_meta: vec![],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plan_round_trips_through_json() {
        let plan = Plan::paper(2000, 7);
        let text = serde_json::to_string(&plan).unwrap();
        let back: Plan = serde_json::from_str(&text).unwrap();
        assert_eq!(plan, back);
    }

    /// The cost split: every point on exactly one device, in point order there; longest first
    /// to the least-loaded device (the width80 row's five heights on two GPUs: the tallest with
    /// the two shortest against the middle two, 88 against 80 — the split its slices used by
    /// hand); no device above the best split by more than one point;
    /// as many empty devices as there are devices beyond the points; 0 devices as 1.
    #[test]
    fn points_spread_over_devices_by_cost() {
        let costs = [8.0, 16.0, 32.0, 48.0, 64.0];
        assert_eq!(
            partition_by_cost(&costs, 2),
            vec![vec![0, 1, 4], vec![2, 3]]
        );
        assert_eq!(
            partition_by_cost(&costs, 4),
            vec![vec![4], vec![3], vec![2], vec![0, 1]]
        );
        assert_eq!(partition_by_cost(&costs, 1), vec![vec![0, 1, 2, 3, 4]]);
        assert_eq!(partition_by_cost(&costs, 0), vec![vec![0, 1, 2, 3, 4]]);
        assert_eq!(partition_by_cost(&[1.0], 3), vec![vec![0], vec![], vec![]]);
        assert_eq!(partition_by_cost(&[], 2), vec![Vec::<usize>::new(), vec![]]);
        // Many random-ish costs: a partition, and LPT's bound (max ≤ mean + largest).
        let costs: Vec<f64> = (0..97).map(|k| ((k * 7919) % 101) as f64 + 1.0).collect();
        for n in 1..=8 {
            let parts = partition_by_cost(&costs, n);
            let mut all: Vec<usize> = parts.iter().flatten().copied().collect();
            all.sort_unstable();
            assert_eq!(all, (0..97).collect::<Vec<_>>());
            for p in &parts {
                assert!(p.windows(2).all(|w| w[0] < w[1]));
            }
            let loads: Vec<f64> = parts
                .iter()
                .map(|p| p.iter().map(|&k| costs[k]).sum())
                .collect();
            let total: f64 = costs.iter().sum();
            let top = loads.iter().cloned().fold(0.0, f64::max);
            assert!(top <= total / n as f64 + 101.0, "{n}: {loads:?}");
            assert_eq!(parts, partition_by_cost(&costs, n), "deterministic");
        }
    }

    /// On N GPUs a sweep takes the slowest device's share: never more than on one, about 1/N
    /// of it for many equal points, and never less than its longest point alone.
    #[test]
    fn gpu_seconds_shrink_with_gpus_to_the_longest_point() {
        let plans: Vec<Plan> = (0..64).map(|k| Plan::paper(4000, k + 1)).collect();
        let one = gpu_seconds_at(&plans, 1, GPU_RATE_ENSEMBLE, GPU_STEP_SECONDS);
        assert!((one - gpu_seconds(&plans)).abs() < 1e-9 * one);
        let four = gpu_seconds_at(&plans, 4, GPU_RATE_ENSEMBLE, GPU_STEP_SECONDS);
        assert!((four - one / 4.0).abs() < 1e-9 * one, "{one} {four}");
        let longest = particle_steps(&plans[0]) / GPU_RATE_ALONE;
        assert!(
            (gpu_seconds_at(&plans, 1000, GPU_RATE_ENSEMBLE, GPU_STEP_SECONDS) - longest).abs()
                < 1e-9 * longest
        );
        // A point big enough to fill the card alone runs at the ensemble rate, not at the
        // lone small silo's: 64 000 grains alone are their particle-steps / 3.6e9, far less
        // than / 5e8.
        let big = vec![Plan::paper(64_000, 1)];
        let t = gpu_seconds_at(&big, 1, GPU_RATE_ENSEMBLE, GPU_STEP_SECONDS);
        assert!((t - particle_steps(&big[0]) / GPU_RATE_ENSEMBLE).abs() < 1e-9 * t);
    }

    #[test]
    fn paper_grains_derive_mass_and_diameter() {
        let g = Plan::paper(10, 1).grains;
        assert!((g.mass_ave() - std::f64::consts::PI).abs() < 1e-12);
        assert!((g.max_diameter() - 1.2).abs() < 1e-12);
    }
}
