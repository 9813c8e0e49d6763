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
    /// Advances up to `steps` steps as [`Backend::advance`] does, taking the observations of
    /// `sampling.record` at their cadences (each appended to `out` with its index in
    /// `record`, also those made before an error, which is returned after them) and ending
    /// early at the first stop check whose kinetic energy is below its threshold. Returns the
    /// steps taken. The same steps and observations as advancing and observing in turn (this
    /// default does exactly that); an ensemble's point ([`crate::Member`]) takes them without
    /// waking its point's thread between samples.
    fn advance_sampling(
        &mut self,
        steps: u64,
        sampling: &Sampling,
        out: &mut Vec<(usize, Observation)>,
    ) -> Result<u64> {
        let mut done = 0;
        for at in sampling.offsets(steps) {
            self.advance(at - done)?;
            done = at;
            if sampling.observe_at(at, &mut |req| self.observe(req), out)? {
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
    /// The run is done with this backend: it is never stepped, observed nor downloaded again
    /// (only its name, device, grains, step, time and base are still asked by the run). A point
    /// of an ensemble may leave its group here ([`crate::group::Member::leave_on_release`]), so
    /// the others step on while it writes its summary, tables and last checkpoint. By default
    /// nothing: the state stays readable.
    fn release(&mut self) {}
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

    /// The first event after `at` steps into the advance.
    pub fn next_after(self, at: u64) -> u64 {
        let (first, every) = (self.first.max(1), self.every.max(1));
        if at < first {
            first
        } else {
            first + ((at - first) / every + 1) * every
        }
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
    /// Observations to record, each at its cadence (at an offset where several are due, in
    /// this order).
    pub record: Vec<(Cadence, ObserveRequest)>,
    /// When to check, and the kinetic energy below which a check ends the advance [erg].
    pub stop: Option<(Cadence, f64)>,
}

impl Sampling {
    fn cadences(&self) -> impl Iterator<Item = Cadence> + '_ {
        let stop = self.stop.iter().map(|(c, _)| *c);
        self.record.iter().map(|(c, _)| *c).chain(stop)
    }

    /// The offsets within an advance of `steps` at which it observes (to record, to check or
    /// both), ascending, each once.
    pub fn offsets(&self, steps: u64) -> Vec<u64> {
        let mut v: Vec<u64> = self.cadences().flat_map(|c| c.offsets(steps)).collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// The first offset after `at` at which it observes.
    pub fn next_after(&self, at: u64) -> Option<u64> {
        self.cadences().map(|c| c.next_after(at)).min()
    }

    /// The observations due `at` steps into the advance, in the order they are taken: each
    /// recorded probe's (`Some` of its index in `record`), then, where a check falls there and
    /// no record gives it a kinetic energy, the check's own scalars (`None`).
    pub fn due(&self, at: u64) -> Vec<(Option<usize>, ObserveRequest)> {
        let mut v: Vec<(Option<usize>, ObserveRequest)> = self
            .record
            .iter()
            .enumerate()
            .filter(|(_, (c, _))| c.at(at))
            .map(|(i, (_, req))| (Some(i), req.clone()))
            .collect();
        if v.is_empty() && self.stop.is_some_and(|(c, _)| c.at(at)) {
            v.push((None, ObserveRequest::default()));
        }
        v
    }

    /// Takes the observations of [`Sampling::due`]`(at)`, made in its order (`taken`, one per
    /// entry, up to the first error): the recorded ones go into `out`, and the result says
    /// whether a check there ends the advance (its kinetic energy is that of any observation of
    /// the same step: the first). The first error is returned, after the records before it.
    pub fn conclude(
        &self,
        at: u64,
        due: &[(Option<usize>, ObserveRequest)],
        taken: impl IntoIterator<Item = Result<Observation>>,
        out: &mut Vec<(usize, Observation)>,
    ) -> Result<bool> {
        let mut ke = None;
        for ((which, _), o) in due.iter().zip(taken) {
            let o = o?;
            ke.get_or_insert(o.kinetic_energy);
            if let Some(i) = which {
                out.push((*i, o));
            }
        }
        match (self.stop, ke) {
            (Some((c, below)), Some(ke)) if c.at(at) => Ok(ke < below),
            _ => Ok(false),
        }
    }

    /// Takes the observations due `at` steps into the advance through `observe` (the recorded
    /// ones into `out`), and says whether a check there ends it (its kinetic energy is that of
    /// any observation of the same step: the first recorded one, else one taken for it).
    pub fn observe_at(
        &self,
        at: u64,
        observe: &mut dyn FnMut(&ObserveRequest) -> Result<Observation>,
        out: &mut Vec<(usize, Observation)>,
    ) -> Result<bool> {
        let due = self.due(at);
        // Lazily: nothing after the first failed observation is taken.
        let taken = due.iter().map(|(_, req)| observe(req));
        self.conclude(at, &due, taken, out)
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
        assert_eq!(
            (
                c(3, 5).next_after(0),
                c(3, 5).next_after(3),
                c(3, 5).next_after(7)
            ),
            (3, 8, 8)
        );
        // Records every 1 000 steps from 300 and every 2 000 from 1 300, checks every 2 000 from
        // 1 300: each offset once, the records in their order.
        let s = Sampling {
            record: vec![
                (c(300, 1000), ObserveRequest::default()),
                (c(1300, 2000), ObserveRequest::everything()),
            ],
            stop: Some((c(1300, 2000), 1.0)),
        };
        assert_eq!(s.offsets(4000), vec![300, 1300, 2300, 3300]);
        assert_eq!(s.next_after(300), Some(1300));
        let calm = |req: &ObserveRequest| {
            Ok(Observation {
                kinetic_energy: if req.psi6 { 0.5 } else { 0.25 },
                ..Default::default()
            })
        };
        let mut out = Vec::new();
        assert!(s.observe_at(1300, &mut |r| calm(r), &mut out).unwrap());
        assert_eq!(out.iter().map(|(i, _)| *i).collect::<Vec<_>>(), vec![0, 1]);
        assert!(!s.observe_at(300, &mut |r| calm(r), &mut out).unwrap());
        assert_eq!(out.len(), 3);
        let only_checks = Sampling {
            record: vec![],
            ..s.clone()
        };
        assert_eq!(only_checks.offsets(4000), vec![1300, 3300]);
        let mut none = Vec::new();
        assert!(
            only_checks
                .observe_at(1300, &mut |r| calm(r), &mut none)
                .unwrap()
        );
        assert!(none.is_empty());
    }
}
