//! Ensembles: the points of a sweep stepped together as independent silos of one engine (on
//! the GPU one set of arrays and launches, so that many small silos fill the device), each
//! point still driven by its own [`crate::run::run_from`] — its own stages, probes, hooks,
//! sink and checkpoints — through a [`Member`], a [`Backend`] for one silo of the group.
//!
//! Lockstep: a member's `advance(n)` waits until every live member has asked to advance; the
//! last to ask advances the whole group by the smallest request, and members whose request is
//! met go on (to sample, run hooks, checkpoint) while the others wait. A member that finishes
//! leaves (its silo is switched off). Every silo's trajectory depends only on its own steps,
//! never on how they are batched, so each point ends bitwise where it ends alone.

use crate::backend::{Backend, Sampling};
use crate::error::{DemError, Result};
use crate::measure::{Observation, ObserveRequest};
use crate::state::{BaseMotion, Snapshot};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Instant;

/// An engine holding several independent silos that advance together.
pub trait Group: Send {
    /// Short backend name ("cpu", "cuda").
    fn name(&self) -> &'static str;
    /// Device description.
    fn device(&self) -> String;
    /// Number of silos.
    fn silos(&self) -> usize;
    /// Grains of one silo.
    fn grains(&self, silo: usize) -> usize;
    /// Time step [s] (shared by all silos).
    fn dt(&self) -> f64;
    /// Steps taken by the active silos (all active silos are at the same step).
    fn step(&self) -> u64;
    /// Advances every active silo by `steps`. Returns the silos that failed (each with its
    /// error; the others advanced normally), or an error that loses the whole group (e.g. a
    /// device failure).
    fn advance(&mut self, steps: u64) -> Result<Vec<(usize, DemError)>>;
    /// Stops stepping a silo (finished or failed); it is never stepped again.
    fn deactivate(&mut self, silo: usize) -> Result<()>;
    /// The silo's point has left: it is never stepped, observed nor downloaded again, so the
    /// group may free what it holds (a GPU ensemble drops it from its arrays). By default
    /// [`Group::deactivate`].
    fn release(&mut self, silo: usize) -> Result<()> {
        self.deactivate(silo)
    }
    /// How often the group rebuilt itself without the silos released so far, and the wall time
    /// that took [s] (counted in its advances' time). None by default.
    fn compactions(&self) -> (u64, f64) {
        (0, 0.0)
    }
    /// Measures one silo.
    fn observe(&mut self, silo: usize, req: &ObserveRequest) -> Result<Observation>;
    /// Measures several silos (or one several ways) at the current step, one result per
    /// request in their order; each the same as [`Group::observe`]'s. By default one after
    /// another; a GPU ensemble launches them all before it waits for any.
    fn observe_many(&mut self, reqs: &[(usize, ObserveRequest)]) -> Vec<Result<Observation>> {
        reqs.iter()
            .map(|(silo, req)| self.observe(*silo, req))
            .collect()
    }
    /// Copies one silo's state.
    fn download(&self, silo: usize) -> Result<Snapshot>;
    /// One silo's base motion.
    fn base(&self, silo: usize) -> BaseMotion;
    /// Sets one silo's base velocity from the current step on [cm/s].
    fn set_base_velocity(&mut self, silo: usize, velocity: f64) -> Result<()>;
    /// The longest advance a point's driver asks for ([`Backend::max_batch`]).
    fn max_batch(&self) -> u64 {
        crate::backend::MAX_BATCH
    }
}

struct State {
    group: Box<dyn Group>,
    /// Steps each member still waits for (0: not waiting).
    want: Vec<u64>,
    /// Members still running.
    live: Vec<bool>,
    /// An error for a member, handed over at its next call.
    failed: Vec<Option<DemError>>,
    timing: Timing,
    /// When the last advance ended.
    batch_end: Option<Instant>,
    /// Each member's observations still to take during its advance, if any.
    sampling: Vec<Option<Pending>>,
    /// Each member's samples taken during its advance (with their index in its sampling's
    /// `record`), handed over when it is woken.
    taken: Vec<Vec<(usize, Observation)>>,
}

/// A member's observations still to take during its advance.
struct Pending {
    sampling: Sampling,
    /// Steps of the member's advance taken so far.
    elapsed: u64,
    /// Steps of its advance in all.
    steps: u64,
}

impl Pending {
    /// Steps from now to its next observation, if one falls within its advance.
    fn next(&self) -> Option<u64> {
        self.sampling
            .next_after(self.elapsed)
            .filter(|&at| at <= self.steps)
            .map(|at| at - self.elapsed)
    }
}

/// Where an ensemble's wall time went, from its members' start: stepping (the group's advances,
/// each ending with the device's error check, so the GPU time of those steps), observations,
/// and the rest (host work of the points between batches: writing tables, hooks, waiting for
/// the slowest point to ask for its next batch).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timing {
    /// Time inside the group's advances [s].
    pub stepping_s: f64,
    /// Time inside observations and downloads [s].
    pub observing_s: f64,
    /// Of `observing_s`, the time of the samples the group took between its advances (one
    /// [`Group::observe_many`] a sample step, every point's samples due there) [s]; the rest
    /// is the members' own observations and downloads (hooks, snapshots, checkpoints).
    pub sampling_s: f64,
    /// Sample steps taken by the group (its `observe_many` calls).
    pub sample_steps: u64,
    /// Of those, the ones where some sample asked for more than the scalars (a stress field, a
    /// wall profile or contacts, ψ6, contacts), and their time, part of `sampling_s` [s].
    pub field_steps: u64,
    /// The time of the `field_steps` [s].
    pub field_s: f64,
    /// The members' own downloads (checkpoints, snapshots, final states), and their time, part
    /// of `observing_s` [s].
    pub downloads: u64,
    /// The time of the `downloads` [s].
    pub download_s: f64,
    /// Wall time since the members were made [s].
    pub wall_s: f64,
    /// Advances of the whole group.
    pub advances: u64,
    /// Batches: the advances after which points were woken (the others only took samples).
    pub batches: u64,
    /// Steps advanced in all.
    pub steps: u64,
    /// Sum, over every member's next request after an advance, of the time from the end of
    /// that advance to the request [s]: the points' host work between batches (observing,
    /// tables, hooks, checkpoints) plus their wake-up.
    pub member_back_s: f64,
    /// Requests counted in `member_back_s`.
    pub member_backs: u64,
    /// Times the group rebuilt itself without the silos of the points that had left
    /// ([`Group::compactions`]).
    pub compactions: u64,
    /// Wall time of those rebuilds, part of `stepping_s` [s].
    pub compacting_s: f64,
}

impl Timing {
    /// The wall time in neither stepping nor observing [s].
    pub fn between_s(&self) -> f64 {
        (self.wall_s - self.stepping_s - self.observing_s).max(0.0)
    }

    /// One line for a run's log, e.g. `stepping 71 % of 175.2 s (…)`.
    pub fn summary(&self) -> String {
        let pct = |x: f64| 100.0 * x / self.wall_s.max(1e-9);
        format!(
            "stepping {:.0} % of {:.1} s of wall time, observing {:.0} % ({:.2} s: {} sample steps at {:.2} ms, {} of them with fields at {:.2} ms; {} downloads at {:.2} ms; {:.2} s the points' other observations), between batches {:.0} % ({} advances, {:.0} steps each on average, in {} batches; a woken point asked for its next batch {:.2} ms later on average, its own observations included; {:.2} ms a batch neither stepping nor observing){}",
            pct(self.stepping_s),
            self.wall_s,
            pct(self.observing_s),
            self.observing_s,
            self.sample_steps,
            1e3 * self.sampling_s / self.sample_steps.max(1) as f64,
            self.field_steps,
            1e3 * self.field_s / self.field_steps.max(1) as f64,
            self.downloads,
            1e3 * self.download_s / self.downloads.max(1) as f64,
            (self.observing_s - self.sampling_s - self.download_s).max(0.0),
            pct(self.between_s()),
            self.advances,
            self.steps as f64 / self.advances.max(1) as f64,
            self.batches,
            1e3 * self.member_back_s / self.member_backs.max(1) as f64,
            1e3 * self.between_s() / self.batches.max(1) as f64,
            if self.compactions > 0 {
                format!(
                    "; compacted {} times without the points that had left ({:.2} s of the stepping)",
                    self.compactions, self.compacting_s
                )
            } else {
                String::new()
            }
        )
    }
}

/// A group shared by its members.
pub struct Lockstep {
    state: Mutex<State>,
    turn: Condvar,
    born: Instant,
}

/// A handle on an ensemble's [`Timing`], valid after its members are gone.
#[derive(Clone)]
pub struct TimingHandle(Arc<Lockstep>);

impl TimingHandle {
    /// The ensemble's timing so far (None if a member panicked holding it).
    pub fn timing(&self) -> Option<Timing> {
        let st = self.0.state.lock().ok()?;
        let (compactions, compacting_s) = st.group.compactions();
        Some(Timing {
            wall_s: self.0.born.elapsed().as_secs_f64(),
            compactions,
            compacting_s,
            ..st.timing
        })
    }
}

impl Lockstep {
    /// Wraps a group and makes one member per silo (in silo order).
    pub fn members(group: Box<dyn Group>) -> Vec<Member> {
        let n = group.silos();
        let (name, device) = (group.name(), group.device());
        let dt = group.dt();
        let grains: Vec<usize> = (0..n).map(|s| group.grains(s)).collect();
        let step = group.step();
        let bases: Vec<BaseMotion> = (0..n).map(|s| group.base(s)).collect();
        let max_batch = group.max_batch();
        let shared = Arc::new(Lockstep {
            state: Mutex::new(State {
                group,
                want: vec![0; n],
                live: vec![true; n],
                failed: (0..n).map(|_| None).collect(),
                timing: Timing::default(),
                batch_end: None,
                sampling: (0..n).map(|_| None).collect(),
                taken: vec![Vec::new(); n],
            }),
            turn: Condvar::new(),
            born: Instant::now(),
        });
        (0..n)
            .map(|silo| Member {
                shared: shared.clone(),
                silo,
                name,
                device: format!("{device}, silo {} of an ensemble of {n}", silo + 1),
                grains: grains[silo],
                dt,
                step,
                base: bases[silo],
                max_batch,
                left: false,
                released: false,
                leave_on_release: false,
            })
            .collect()
    }

    /// Advances the group while every live member waits: to the nearest of the members'
    /// requests and samples, observing the members whose sample falls there, until some
    /// member's request is met or a member failed. Members are woken only then, not at every
    /// sample.
    fn drive(st: &mut State) {
        let n = st.want.len();
        loop {
            let m = (0..n)
                .filter(|&k| st.live[k])
                .flat_map(|k| {
                    [
                        Some(st.want[k]),
                        st.sampling[k].as_ref().and_then(Pending::next),
                    ]
                })
                .flatten()
                .min()
                .unwrap_or(0);
            if m == 0 {
                return;
            }
            let t = Instant::now();
            let result = st.group.advance(m);
            st.timing.stepping_s += t.elapsed().as_secs_f64();
            st.timing.advances += 1;
            st.timing.steps += m;
            for k in 0..n {
                if st.live[k] {
                    st.want[k] -= m;
                    if let Some(p) = st.sampling[k].as_mut() {
                        p.elapsed += m;
                    }
                }
            }
            match result {
                Ok(failed) => {
                    for (k, e) in failed {
                        if k < n {
                            let _ = st.group.deactivate(k);
                            st.failed[k] = Some(e);
                        }
                    }
                }
                Err(e) => {
                    // The whole group is lost: every live member gets the error.
                    let msg = e.to_string();
                    for k in 0..n {
                        if st.live[k] {
                            st.failed[k] = Some(DemError::Backend {
                                backend: "ensemble",
                                message: msg.clone(),
                            });
                        }
                    }
                }
            }
            // The samples due now, of the members still stepping, asked of the group at once.
            let mut asks = Vec::new();
            let mut reqs = Vec::new();
            for k in 0..n {
                if !st.live[k] || st.failed[k].is_some() {
                    continue;
                }
                let Some(p) = st.sampling[k].take() else {
                    continue;
                };
                let due = p.sampling.due(p.elapsed);
                reqs.extend(due.iter().map(|(_, req)| (k, req.clone())));
                asks.push((k, p, due));
            }
            let t = Instant::now();
            let mut results = if reqs.is_empty() {
                Vec::new()
            } else {
                let r = st.group.observe_many(&reqs);
                let dt = t.elapsed().as_secs_f64();
                st.timing.sampling_s += dt;
                st.timing.sample_steps += 1;
                if reqs.iter().any(|(_, q)| *q != ObserveRequest::default()) {
                    st.timing.field_steps += 1;
                    st.timing.field_s += dt;
                }
                r
            }
            .into_iter();
            for (k, p, due) in asks {
                let taken: Vec<_> = results.by_ref().take(due.len()).collect();
                let stop = p
                    .sampling
                    .conclude(p.elapsed, &due, taken, &mut st.taken[k]);
                match stop {
                    // The check ends this member's advance here.
                    Ok(true) => st.want[k] = 0,
                    Ok(false) => {
                        if p.next().is_some() {
                            st.sampling[k] = Some(p);
                        }
                    }
                    Err(e) => {
                        let _ = st.group.deactivate(k);
                        st.failed[k] = Some(e);
                    }
                }
            }
            st.timing.observing_s += t.elapsed().as_secs_f64();
            st.batch_end = Some(Instant::now());
            let released =
                (0..n).any(|k| st.live[k] && (st.want[k] == 0 || st.failed[k].is_some()));
            if released {
                st.timing.batches += 1;
                return;
            }
        }
    }

    fn lock(&self) -> Result<MutexGuard<'_, State>> {
        self.state.lock().map_err(|_| DemError::Backend {
            backend: "ensemble",
            message: "a point of the ensemble panicked while holding it".into(),
        })
    }
}

/// One silo of a [`Lockstep`] group, as a [`Backend`]. Dropping it leaves the group.
pub struct Member {
    shared: Arc<Lockstep>,
    silo: usize,
    name: &'static str,
    device: String,
    grains: usize,
    dt: f64,
    step: u64,
    base: BaseMotion,
    max_batch: u64,
    /// No longer stepped: it left, or its silo failed (still read for its failure record).
    left: bool,
    /// Its silo released ([`Member::leave`]): never read again.
    released: bool,
    /// Whether [`Backend::release`] leaves the group ([`Member::leave_on_release`]).
    leave_on_release: bool,
}

impl Member {
    /// Leaves the group: the silo is no longer stepped nor read, the others stop waiting for
    /// it, and the group may free it ([`Group::release`]; also a failed point's silo, which
    /// stayed readable for its failure record until now).
    pub fn leave(&mut self) {
        if self.released {
            return;
        }
        self.left = true;
        self.released = true;
        // A poisoned lock means another member panicked; its members fail on their own.
        if let Ok(mut st) = self.shared.state.lock() {
            st.live[self.silo] = false;
            st.want[self.silo] = 0;
            let _ = st.group.release(self.silo);
        }
        self.shared.turn.notify_all();
    }

    /// Whether the run's [`Backend::release`] (at its end, once it has read its last state)
    /// leaves the group, so that the other points no longer wait for this one while it writes
    /// its files; its silo cannot be read after that. `silo run` asks for it; by default the
    /// silo stays readable (e.g. its final state downloaded after [`crate::run::run`]) until
    /// [`Member::leave`] or the member's drop.
    pub fn leave_on_release(&mut self, yes: bool) {
        self.leave_on_release = yes;
    }

    /// An error once the silo is released: it holds nothing to read or change.
    fn held(&self) -> Result<()> {
        if self.released {
            return Err(DemError::StateMismatch(
                "this point has left its ensemble; its silo is no longer held".into(),
            ));
        }
        Ok(())
    }

    /// This member's silo index in the group.
    pub fn silo(&self) -> usize {
        self.silo
    }

    /// Waits until every live member has asked to advance; the last to ask drives the group
    /// (see [`Lockstep::drive`]). This member's observations land in `out`, before its error.
    fn advance_with(
        &mut self,
        steps: u64,
        sampling: Option<&Sampling>,
        out: &mut Vec<(usize, Observation)>,
    ) -> Result<u64> {
        if self.left {
            return Err(DemError::StateMismatch(
                "this point has left its ensemble".into(),
            ));
        }
        if steps == 0 {
            return Ok(0);
        }
        let me = self.silo;
        let mut st = self.shared.lock()?;
        if let Some(t) = st.batch_end {
            st.timing.member_back_s += t.elapsed().as_secs_f64();
            st.timing.member_backs += 1;
        }
        let start = st.group.step();
        st.want[me] = steps;
        st.sampling[me] = sampling
            .map(|s| Pending {
                sampling: s.clone(),
                elapsed: 0,
                steps,
            })
            .filter(|p| p.next().is_some());
        loop {
            if let Some(e) = st.failed[me].take() {
                out.append(&mut st.taken[me]);
                st.want[me] = 0;
                st.sampling[me] = None;
                st.live[me] = false;
                self.left = true;
                self.step = st.group.step();
                drop(st);
                self.shared.turn.notify_all();
                return Err(e);
            }
            if st.want[me] == 0 {
                out.append(&mut st.taken[me]);
                self.step = st.group.step();
                return Ok(self.step - start);
            }
            let everyone_waits = st.live.iter().zip(&st.want).all(|(&l, &w)| !l || w > 0);
            if everyone_waits {
                Lockstep::drive(&mut st);
                self.shared.turn.notify_all();
            } else {
                st = self.shared.turn.wait(st).map_err(|_| DemError::Backend {
                    backend: "ensemble",
                    message: "a point of the ensemble panicked".into(),
                })?;
            }
        }
    }

    /// A handle on the ensemble's timing, to read once the members are done.
    pub fn timing(&self) -> TimingHandle {
        TimingHandle(self.shared.clone())
    }
}

impl Drop for Member {
    fn drop(&mut self) {
        self.leave();
    }
}

impl Backend for Member {
    fn name(&self) -> &'static str {
        self.name
    }
    fn device(&self) -> String {
        self.device.clone()
    }
    fn grains(&self) -> usize {
        self.grains
    }
    fn step(&self) -> u64 {
        self.step
    }
    fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }
    fn base(&self) -> BaseMotion {
        self.base
    }
    fn set_base_velocity(&mut self, velocity: f64) -> Result<()> {
        self.held()?;
        let mut st = self.shared.lock()?;
        st.group.set_base_velocity(self.silo, velocity)?;
        self.base = st.group.base(self.silo);
        Ok(())
    }
    fn advance(&mut self, steps: u64) -> Result<()> {
        self.advance_with(steps, None, &mut Vec::new()).map(|_| ())
    }
    fn advance_sampling(
        &mut self,
        steps: u64,
        sampling: &Sampling,
        out: &mut Vec<(usize, Observation)>,
    ) -> Result<u64> {
        self.advance_with(steps, Some(sampling), out)
    }
    fn max_batch(&self) -> u64 {
        self.max_batch
    }
    fn observe(&mut self, req: &ObserveRequest) -> Result<Observation> {
        self.held()?;
        let mut st = self.shared.lock()?;
        let t = Instant::now();
        let o = st.group.observe(self.silo, req);
        st.timing.observing_s += t.elapsed().as_secs_f64();
        o
    }
    fn download(&self) -> Result<Snapshot> {
        self.held()?;
        let mut st = self.shared.lock()?;
        let t = Instant::now();
        let d = st.group.download(self.silo);
        let dt = t.elapsed().as_secs_f64();
        st.timing.observing_s += dt;
        st.timing.downloads += 1;
        st.timing.download_s += dt;
        d
    }
    fn upload(&mut self, _snapshot: &Snapshot) -> Result<()> {
        Err(DemError::StateMismatch(
            "a point of an ensemble cannot be replaced; run it alone to resume it".into(),
        ))
    }
    /// Leaves the group ([`Member::leave`]) where [`Member::leave_on_release`] asked for it:
    /// the other points step on while this one writes its summary, tables and last checkpoint.
    /// Otherwise nothing: the silo stays readable until the member leaves or is dropped.
    fn release(&mut self) {
        if self.leave_on_release {
            self.leave();
        }
    }
}

/// A group of CPU backends stepped one after the other: the reference for the lockstep logic
/// (and a way to run a sweep's points side by side on the CPU).
pub struct CpuGroup {
    silos: Vec<crate::CpuBackend>,
    active: Vec<bool>,
    step: u64,
    dt: f64,
}

impl CpuGroup {
    /// One backend per (model, snapshot); all must share dt and the starting step.
    pub fn new(
        models: &[crate::Model],
        snapshots: &[Snapshot],
        threads: usize,
    ) -> Result<CpuGroup> {
        if models.is_empty() || models.len() != snapshots.len() {
            return Err(DemError::StateMismatch(
                "a group needs one model per snapshot".into(),
            ));
        }
        let (dt, step) = (models[0].dt, snapshots[0].step);
        if models
            .iter()
            .zip(snapshots)
            .any(|(m, s)| m.dt != dt || s.step != step)
        {
            return Err(DemError::StateMismatch(
                "all silos of a group must share dt and the step count".into(),
            ));
        }
        let silos = models
            .iter()
            .zip(snapshots)
            .map(|(m, s)| crate::CpuBackend::new(*m, s, threads))
            .collect::<Result<Vec<_>>>()?;
        Ok(CpuGroup {
            active: vec![true; silos.len()],
            silos,
            step,
            dt,
        })
    }
}

impl Group for CpuGroup {
    fn name(&self) -> &'static str {
        "cpu"
    }
    fn device(&self) -> String {
        self.silos[0].device()
    }
    fn silos(&self) -> usize {
        self.silos.len()
    }
    fn grains(&self, silo: usize) -> usize {
        self.silos[silo].grains()
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn step(&self) -> u64 {
        self.step
    }
    fn advance(&mut self, steps: u64) -> Result<Vec<(usize, DemError)>> {
        let mut failed = Vec::new();
        for (k, b) in self.silos.iter_mut().enumerate() {
            if self.active[k]
                && let Err(e) = b.advance(steps)
            {
                failed.push((k, e));
            }
        }
        self.step += steps;
        Ok(failed)
    }
    fn deactivate(&mut self, silo: usize) -> Result<()> {
        self.active[silo] = false;
        Ok(())
    }
    fn observe(&mut self, silo: usize, req: &ObserveRequest) -> Result<Observation> {
        self.silos[silo].observe(req)
    }
    fn download(&self, silo: usize) -> Result<Snapshot> {
        self.silos[silo].download()
    }
    fn base(&self, silo: usize) -> BaseMotion {
        self.silos[silo].base()
    }
    fn set_base_velocity(&mut self, silo: usize, velocity: f64) -> Result<()> {
        self.silos[silo].set_base_velocity(velocity)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Model, init};

    /// The models and filled starts of two 60-grain paper columns (seeds 1 and 2).
    fn two_points() -> (Vec<Model>, Vec<Snapshot>) {
        (1..=2)
            .map(|seed| {
                let plan = silo_plan::Plan::paper(60, seed);
                (
                    Model::from_plan(&plan).unwrap(),
                    init::initial_snapshot(&plan).unwrap(),
                )
            })
            .unzip()
    }

    /// The timing counts every advance of the group once (not once per member), the steps
    /// advanced, and the time spent stepping and observing, within the wall time.
    #[test]
    fn timing_counts_the_group_advances_and_observations() {
        let (models, starts) = two_points();
        let group = CpuGroup::new(&models, &starts, 1).unwrap();
        let members = Lockstep::members(Box::new(group));
        let handle = members[0].timing();
        std::thread::scope(|scope| {
            for mut m in members {
                scope.spawn(move || {
                    for _ in 0..3 {
                        m.advance(40).unwrap();
                        m.observe(&Default::default()).unwrap();
                    }
                    m.download().unwrap();
                    m.leave();
                });
            }
        });
        let t = handle.timing().unwrap();
        assert_eq!((t.advances, t.steps), (3, 120), "{t:?}");
        assert!(t.stepping_s > 0.0 && t.observing_s > 0.0, "{t:?}");
        assert!(t.stepping_s + t.observing_s <= t.wall_s + 1e-9, "{t:?}");
        // Every advance woke both points; each asked again after the first two.
        assert_eq!((t.batches, t.member_backs), (3, 4), "{t:?}");
        // Each point's download counted, within the observing.
        assert_eq!(t.downloads, 2, "{t:?}");
        assert!(t.download_s > 0.0 && t.download_s <= t.observing_s, "{t:?}");
        let line = t.summary();
        assert!(
            line.contains("3 advances, 40 steps each on average, in 3 batches"),
            "{line}"
        );
    }

    /// A point sampling inside its advance is not woken between its samples: the group advances
    /// from sample to sample of it (and to the other point's request) and hands the samples
    /// over at the end, the same as the point takes alone; a stop check that is met ends its
    /// advance at that check.
    #[test]
    fn samples_inside_an_advance_do_not_wake_the_point() {
        let (models, starts) = two_points();
        let sampling = |below: f64| Sampling {
            record: vec![(
                crate::Cadence {
                    first: 7,
                    every: 10,
                },
                ObserveRequest::default(),
            )],
            stop: Some((
                crate::Cadence {
                    first: 30,
                    every: 30,
                },
                below,
            )),
        };
        // Alone: a CPU backend's default advance_sampling (advance and observe in turn).
        let mut alone = crate::CpuBackend::new(models[0], &starts[0], 1).unwrap();
        let mut want = Vec::new();
        assert_eq!(
            alone
                .advance_sampling(100, &sampling(0.0), &mut want)
                .unwrap(),
            100
        );
        assert_eq!(
            want.iter().map(|o| o.1.step).collect::<Vec<_>>(),
            (0..10)
                .map(|k| starts[0].step + 7 + 10 * k)
                .collect::<Vec<_>>()
        );
        let group = CpuGroup::new(&models, &starts, 1).unwrap();
        let members = Lockstep::members(Box::new(group));
        let handle = members[0].timing();
        let got = std::thread::scope(|scope| {
            let mut it = members.into_iter();
            let (mut a, mut b) = (it.next().unwrap(), it.next().unwrap());
            let h = scope.spawn(move || {
                let mut out = Vec::new();
                let n = a.advance_sampling(100, &sampling(0.0), &mut out).unwrap();
                // A check that is met (any energy is below infinity) ends the advance at it.
                let mut more = Vec::new();
                let m = a
                    .advance_sampling(100, &sampling(f64::INFINITY), &mut more)
                    .unwrap();
                a.leave();
                (n, out, m, more)
            });
            scope.spawn(move || {
                b.advance(100).unwrap();
                b.advance(100).unwrap();
                b.leave();
            });
            h.join().unwrap()
        });
        assert_eq!(got.0, 100);
        assert_eq!(got.1, want, "samples inside the lockstep = alone");
        assert_eq!(got.2, 30, "the first check met ends the advance");
        assert_eq!(
            got.3
                .iter()
                .map(|o| o.1.step - starts[0].step)
                .collect::<Vec<_>>(),
            vec![107, 117, 127]
        );
        let t = handle.timing().unwrap();
        // To 7, 17, 27, 30 (a check), 37, …, 97, 100: 14 advances to the first batch's end;
        // 7, 17, 27, 30: 4 more to the second; the other point's last 70 steps: the third.
        assert_eq!((t.advances, t.batches), (19, 3), "{t:?}");
    }

    /// A group that counts its observe_many calls and the requests of each.
    struct Counting {
        inner: CpuGroup,
        calls: Arc<Mutex<Vec<usize>>>,
        /// The silos released, in order.
        released: Arc<Mutex<Vec<usize>>>,
        /// A silo whose every advance fails.
        fails: Option<usize>,
    }

    impl Counting {
        fn new(inner: CpuGroup) -> Counting {
            Counting {
                inner,
                calls: Default::default(),
                released: Default::default(),
                fails: None,
            }
        }
    }

    impl Group for Counting {
        fn name(&self) -> &'static str {
            self.inner.name()
        }
        fn device(&self) -> String {
            self.inner.device()
        }
        fn silos(&self) -> usize {
            self.inner.silos()
        }
        fn grains(&self, silo: usize) -> usize {
            self.inner.grains(silo)
        }
        fn dt(&self) -> f64 {
            self.inner.dt()
        }
        fn step(&self) -> u64 {
            self.inner.step()
        }
        fn advance(&mut self, steps: u64) -> Result<Vec<(usize, DemError)>> {
            let mut failed = self.inner.advance(steps)?;
            if let Some(k) = self.fails.filter(|&k| self.inner.active[k]) {
                failed.push((k, DemError::StateMismatch("made to fail".into())));
            }
            Ok(failed)
        }
        fn deactivate(&mut self, silo: usize) -> Result<()> {
            self.inner.deactivate(silo)
        }
        fn release(&mut self, silo: usize) -> Result<()> {
            self.released.lock().unwrap().push(silo);
            self.inner.deactivate(silo)
        }
        fn observe(&mut self, silo: usize, req: &ObserveRequest) -> Result<Observation> {
            self.inner.observe(silo, req)
        }
        fn observe_many(&mut self, reqs: &[(usize, ObserveRequest)]) -> Vec<Result<Observation>> {
            self.calls.lock().unwrap().push(reqs.len());
            self.inner.observe_many(reqs)
        }
        fn download(&self, silo: usize) -> Result<Snapshot> {
            self.inner.download(silo)
        }
        fn base(&self, silo: usize) -> BaseMotion {
            self.inner.base(silo)
        }
        fn set_base_velocity(&mut self, silo: usize, velocity: f64) -> Result<()> {
            self.inner.set_base_velocity(silo, velocity)
        }
    }

    /// The samples of every point due at one step are asked of the group in one call
    /// (`observe_many`, which a GPU ensemble launches at once), each point's several probes
    /// included, and are those each point takes alone.
    #[test]
    fn samples_due_at_one_step_are_asked_of_the_group_at_once() {
        let (models, starts) = two_points();
        let c = |first, every| crate::Cadence { first, every };
        let sampling = Sampling {
            record: vec![
                (c(10, 10), ObserveRequest::default()),
                (c(50, 50), ObserveRequest::everything()),
            ],
            stop: None,
        };
        let alone: Vec<_> = (0..2)
            .map(|k| {
                let mut b = crate::CpuBackend::new(models[k], &starts[k], 1).unwrap();
                let mut out = Vec::new();
                b.advance_sampling(100, &sampling, &mut out).unwrap();
                out
            })
            .collect();
        let group = Counting::new(CpuGroup::new(&models, &starts, 1).unwrap());
        let calls = group.calls.clone();
        let members = Lockstep::members(Box::new(group));
        let handle = members[0].timing();
        let got: Vec<_> = std::thread::scope(|scope| {
            let hs: Vec<_> = members
                .into_iter()
                .map(|mut m| {
                    let sampling = &sampling;
                    scope.spawn(move || {
                        let mut out = Vec::new();
                        m.advance_sampling(100, sampling, &mut out).unwrap();
                        m.leave();
                        out
                    })
                })
                .collect();
            hs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert_eq!(
            got, alone,
            "each point's samples, in the lockstep and alone"
        );
        assert_eq!(got[0].len(), 12);
        // Ten sample steps: two points' wall forces at each, and their fields at 50 and 100.
        assert_eq!(
            *calls.lock().unwrap(),
            vec![2, 2, 2, 2, 4, 2, 2, 2, 2, 4],
            "one call a sample step"
        );
        // The timing counts those ten sample steps, their time within the observing.
        let t = handle.timing().unwrap();
        assert_eq!((t.sample_steps, t.field_steps), (10, 2), "{t:?}");
        assert!(t.sampling_s > 0.0 && t.sampling_s <= t.observing_s, "{t:?}");
        assert!(t.field_s > 0.0 && t.field_s <= t.sampling_s, "{t:?}");
        assert_eq!(t.downloads, 0, "{t:?}");
        let line = t.summary();
        assert!(
            line.contains(": 10 sample steps at ") && line.contains(", 2 of them with fields at "),
            "{line}"
        );
    }

    /// A point that releases its backend (its run's end, before its files are written) leaves
    /// the lockstep there: the others step on without waiting for it, its silo is released
    /// once, and nothing more is read from it.
    #[test]
    fn a_released_point_no_longer_holds_the_others() {
        let (models, starts) = two_points();
        let group = Counting::new(CpuGroup::new(&models, &starts, 1).unwrap());
        let released = group.released.clone();
        let mut members = Lockstep::members(Box::new(group)).into_iter();
        let (mut a, mut b) = (members.next().unwrap(), members.next().unwrap());
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::scope(|scope| {
            scope.spawn(move || {
                a.advance(40).unwrap();
                // By default the run's release keeps the silo readable.
                a.release();
                assert!(a.download().is_ok());
                a.leave_on_release(true);
                a.release();
                // Still what the run reports after its end; its silo no longer to be read.
                assert_eq!(a.step(), 40);
                let e = a.observe(&ObserveRequest::default()).unwrap_err();
                assert!(e.to_string().contains("left its ensemble"), "{e}");
                assert!(a.download().is_err() && a.set_base_velocity(0.0).is_err());
                // The member still held (as while a point writes its files), the other point
                // goes on to its end.
                let other = rx.recv_timeout(std::time::Duration::from_secs(20));
                drop(a);
                assert_eq!(
                    other,
                    Ok(120),
                    "the other point waited for the released one"
                );
            });
            scope.spawn(move || {
                for _ in 0..3 {
                    b.advance(40).unwrap();
                }
                tx.send(b.step()).unwrap();
            });
        });
        assert_eq!(
            *released.lock().unwrap(),
            vec![0, 1],
            "each silo released once"
        );
    }

    /// A failed point's silo stays readable (its failure record) until its point leaves, and is
    /// released then.
    #[test]
    fn a_failed_point_is_released_when_it_leaves() {
        let (models, starts) = two_points();
        let mut group = Counting::new(CpuGroup::new(&models, &starts, 1).unwrap());
        group.fails = Some(0);
        let released = group.released.clone();
        let mut members = Lockstep::members(Box::new(group));
        let mut b = members.pop().unwrap();
        let mut a = members.pop().unwrap();
        std::thread::scope(|scope| {
            scope.spawn(|| {
                assert!(a.advance(40).is_err(), "made to fail");
                assert!(a.download().is_ok(), "read for its failure record");
                // (the other point may have left, and released its silo, meanwhile)
                assert!(
                    !released.lock().unwrap().contains(&0),
                    "the failed silo released before its point left"
                );
                a.leave();
                a.leave();
            });
            scope.spawn(|| {
                b.advance(40).unwrap();
                b.advance(40).unwrap();
                b.leave();
            });
        });
        let mut r = released.lock().unwrap().clone();
        r.sort();
        assert_eq!(
            r,
            vec![0, 1],
            "the failed silo released when its point left, once"
        );
    }
}
