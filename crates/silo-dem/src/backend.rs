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
    /// Advances `steps` steps as [`Backend::advance`] does, observing `sampling.req` after
    /// `sampling.first` steps and every `sampling.every` steps after that (while within
    /// `steps`), each observation appended to `out` — also those made before an error, which
    /// is returned after them. The same steps and observations as advancing and observing in
    /// turn (this default does exactly that); an ensemble's point ([`crate::Member`]) takes
    /// them without waking its point's thread between samples.
    fn advance_sampling(
        &mut self,
        steps: u64,
        sampling: &Sampling,
        out: &mut Vec<Observation>,
    ) -> Result<()> {
        let mut done = 0;
        for at in sampling.offsets(steps) {
            self.advance(at - done)?;
            done = at;
            out.push(self.observe(&sampling.req)?);
        }
        if steps > done {
            self.advance(steps - done)?;
        }
        Ok(())
    }
    /// Copies the full state (grains, contact history, base) to the host.
    fn download(&self) -> Result<Snapshot>;
    /// Replaces the full state; the run continues bitwise as from the downloaded one.
    fn upload(&mut self, snapshot: &Snapshot) -> Result<()>;
}

/// Observations to take during an advance ([`Backend::advance_sampling`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sampling {
    /// Steps from the start of the advance to the first observation (≥ 1).
    pub first: u64,
    /// Steps between observations after the first (≥ 1).
    pub every: u64,
    /// What each observation measures.
    pub req: ObserveRequest,
}

impl Sampling {
    /// The offsets from the start of an advance of `steps` at which it observes, ascending.
    pub fn offsets(&self, steps: u64) -> impl Iterator<Item = u64> + '_ {
        let every = self.every.max(1);
        std::iter::successors(Some(self.first.max(1)), move |&at| at.checked_add(every))
            .take_while(move |&at| at <= steps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_offsets_start_at_first_and_stay_within_the_advance() {
        let s = |first, every| Sampling {
            first,
            every,
            req: ObserveRequest::default(),
        };
        let v = |s: Sampling, n| s.offsets(n).collect::<Vec<_>>();
        assert_eq!(v(s(3, 5), 20), vec![3, 8, 13, 18]);
        assert_eq!(v(s(5, 5), 20), vec![5, 10, 15, 20]);
        assert_eq!(v(s(21, 5), 20), Vec::<u64>::new());
        assert_eq!(v(s(1, 1), 3), vec![1, 2, 3]);
        assert_eq!(v(s(4, 5), 0), Vec::<u64>::new());
    }
}
