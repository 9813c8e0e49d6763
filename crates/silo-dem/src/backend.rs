//! The backend seam: upload a state, advance n steps, observe, download. One virtual call per
//! batch of steps, so the seam costs nothing next to the stepping.

use crate::error::Result;
use crate::measure::{Observation, ObserveRequest};
use crate::state::{BaseMotion, Snapshot};

/// The longest batch of steps by default ([`Backend::max_batch`]).
pub const MAX_BATCH: u64 = 2000;

/// A simulation engine for one silo (CPU now; CUDA implements the same trait).
pub trait Backend {
    /// Short backend name ("cpu", "cuda").
    fn name(&self) -> &'static str;
    /// Human-readable device description (CPU model and threads, GPU name).
    fn device(&self) -> String;
    /// Number of grains.
    fn grains(&self) -> usize;
    /// Steps taken so far.
    fn step(&self) -> u64;
    /// Simulated time [s] (step × dt).
    fn time(&self) -> f64;
    /// Current base motion.
    fn base(&self) -> BaseMotion;
    /// Sets the base velocity from the current step on [cm/s]; the base stays where it is.
    /// Fails on a non-finite velocity, or when the device cannot take it.
    fn set_base_velocity(&mut self, velocity: f64) -> Result<()>;
    /// Advances `steps` steps. Stops at the first non-finite value or escaped grain.
    fn advance(&mut self, steps: u64) -> Result<()>;
    /// The longest advance the run driver asks for between two looks at the interruption flag
    /// and the checkpointer [steps] ([`MAX_BATCH`] unless the backend is faster to drive in
    /// longer ones). Batches are cut at probe and hook samples too; none of this changes a
    /// trajectory: a silo's state after n steps does not depend on how they were batched, and
    /// stage conditions are tested on a cadence of their own
    /// ([`silo_plan::Settle::check_every`]).
    fn max_batch(&self) -> u64 {
        MAX_BATCH
    }
    /// Measures from the forces of the last step (or of the current state after an upload).
    fn observe(&mut self, req: &ObserveRequest) -> Result<Observation>;
    /// Advances up to `steps` steps as [`Backend::advance`] does, observing `sampling.req` at
    /// the offsets of its record cadence (each observation appended to `out`, also those made
    /// before an error, which is returned after them) and of its stop checks, and ending early
    /// at the first check whose kinetic energy is below the threshold. Returns the steps taken.
    /// The same steps and observations as advancing and observing in turn (this default does
    /// exactly that); an ensemble's point ([`crate::Member`]) takes them without waking its
    /// point's thread between samples.
    fn advance_sampling(
        &mut self,
        steps: u64,
        sampling: &Sampling,
        out: &mut Vec<Observation>,
    ) -> Result<u64> {
        let mut done = 0;
        for at in sampling.offsets(steps) {
            self.advance(at - done)?;
            done = at;
            let o = self.observe(&sampling.req)?;
            let stop = sampling.stops(at, &o);
            if sampling.records(at) {
                out.push(o);
            }
            if stop {
                return Ok(done);
            }
        }
        if steps > done {
            self.advance(steps - done)?;
        }
        Ok(steps)
    }
    /// Copies the full state (grains, contact history, base) to the host.
    fn download(&self) -> Result<Snapshot>;
    /// Replaces the full state; the run continues bitwise as from the downloaded one.
    fn upload(&mut self, snapshot: &Snapshot) -> Result<()>;
}

/// Events at a fixed cadence within an advance: `first` steps from its start, then every
/// `every` steps (both ≥ 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cadence {
    /// Steps from the start of the advance to the first event.
    pub first: u64,
    /// Steps between events.
    pub every: u64,
}

impl Cadence {
    /// The events' offsets within an advance of `steps`, ascending.
    pub fn offsets(self, steps: u64) -> impl Iterator<Item = u64> {
        let every = self.every.max(1);
        std::iter::successors(Some(self.first.max(1)), move |&at| at.checked_add(every))
            .take_while(move |&at| at <= steps)
    }

    /// Whether an event falls `at` steps into the advance.
    pub fn at(self, at: u64) -> bool {
        let (first, every) = (self.first.max(1), self.every.max(1));
        at >= first && (at - first).is_multiple_of(every)
    }
}

/// Observations to take during an advance ([`Backend::advance_sampling`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sampling {
    /// When to record an observation (appended to the advance's output).
    pub record: Option<Cadence>,
    /// What each observation measures (the checks' too).
    pub req: ObserveRequest,
    /// When to check, and the kinetic energy below which a check ends the advance [erg].
    pub stop: Option<(Cadence, f64)>,
}

impl Sampling {
    /// The offsets within an advance of `steps` at which it observes (to record, to check or
    /// both), ascending, each once.
    pub fn offsets(&self, steps: u64) -> Vec<u64> {
        let mut v: Vec<u64> = self.record.iter().flat_map(|c| c.offsets(steps)).collect();
        v.extend(self.stop.iter().flat_map(|(c, _)| c.offsets(steps)));
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Whether the observation `at` steps into the advance is recorded.
    pub fn records(&self, at: u64) -> bool {
        self.record.is_some_and(|c| c.at(at))
    }

    /// Whether the observation `o`, `at` steps into the advance, ends it.
    pub fn stops(&self, at: u64, o: &Observation) -> bool {
        self.stop
            .is_some_and(|(c, below)| c.at(at) && o.kinetic_energy < below)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_offsets_start_at_first_and_stay_within_the_advance() {
        let c = |first, every| Cadence { first, every };
        let v = |c: Cadence, n| c.offsets(n).collect::<Vec<_>>();
        assert_eq!(v(c(3, 5), 20), vec![3, 8, 13, 18]);
        assert_eq!(v(c(5, 5), 20), vec![5, 10, 15, 20]);
        assert_eq!(v(c(21, 5), 20), Vec::<u64>::new());
        assert_eq!(v(c(1, 1), 3), vec![1, 2, 3]);
        assert_eq!(v(c(4, 5), 0), Vec::<u64>::new());
        assert!(c(3, 5).at(3) && c(3, 5).at(13) && !c(3, 5).at(2) && !c(3, 5).at(5));
        // Records every 1 000 steps from 300, checks every 2 000 from 1 300: each offset once.
        let s = Sampling {
            record: Some(c(300, 1000)),
            req: ObserveRequest::default(),
            stop: Some((c(1300, 2000), 1.0)),
        };
        assert_eq!(s.offsets(4000), vec![300, 1300, 2300, 3300]);
        assert!(s.records(1300) && !s.records(1000));
        let calm = Observation {
            kinetic_energy: 0.5,
            ..Default::default()
        };
        assert!(s.stops(1300, &calm) && !s.stops(300, &calm));
        let only_checks = Sampling {
            record: None,
            ..s.clone()
        };
        assert_eq!(only_checks.offsets(4000), vec![1300, 3300]);
        assert!(!only_checks.records(1300));
    }
}
