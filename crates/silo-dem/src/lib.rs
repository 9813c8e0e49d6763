//! `silo-dem`: the discrete-element engine for two-dimensional granular silos.
//!
//! The model is that of Blanco-Rodríguez & Pérez-Ángel, Phys. Rev. E 97, 012903 (2018):
//! polydisperse disks with a repulsive spring–dashpot normal force, a Cundall–Strack tangential
//! spring with Coulomb cap, rigid side walls and a movable base obeying the same law, and the
//! velocity-Verlet integrator with a velocity predictor (eq. 8). All arithmetic is float64 in
//! CGS units (cm, g, s; forces in dyn, energies in erg). See `docs/model.md`.
//!
//! The pieces: [`contact`] (the law as pure functions), [`integrator`] (eq. 8), [`neighbor`]
//! (cell grid + Verlet list with history), [`init`] (the hexagonal fill), [`measure`]
//! (forces, stresses, ψ6), [`backend`] (the seam) and [`cpu`] (the reference backend).
//!
//! ```
//! use silo_dem::{init, Backend, CpuBackend, Model, ObserveRequest};
//! use silo_plan::Plan;
//!
//! let plan = Plan::paper(2000, 7); // L = 20 cm, μ = 0.6, R = 0.5 ± 0.1 cm
//! let model = Model::from_plan(&plan)?; // k_n, γ_n, … from t_coll and e_n (eqs. 6–7)
//! let mut sim = CpuBackend::new(model, &init::initial_snapshot(&plan)?, 2)?;
//! sim.advance(10_000)?; // 10 000 × dt = 6.7 ms of simulated time
//! let o = sim.observe(&ObserveRequest::everything())?;
//! println!("base force {} dyn, column {} cm", o.walls.base_normal, o.column_height);
//! assert_eq!(sim.step(), 10_000);
//! # Ok::<(), silo_dem::DemError>(())
//! ```
#![forbid(unsafe_code)]

pub mod backend;
pub mod contact;
pub mod cpu;
pub mod error;
pub mod group;
pub mod init;
pub mod integrator;
pub mod measure;
pub mod neighbor;
pub mod params;
pub mod run;
pub mod state;
pub mod stats;

pub use backend::{Backend, Cadence, Sampling};
pub use cpu::CpuBackend;
pub use error::{Cause, DemError, FailureClass, Result, report};
pub use group::{CpuGroup, Group, Lockstep, Member, Timing, TimingHandle};
pub use measure::{Observation, ObserveRequest};
pub use params::{ContactLaw, Model};
pub use run::RunStatus;
pub use state::{BaseMotion, ContactHistory, GrainState, Snapshot};
