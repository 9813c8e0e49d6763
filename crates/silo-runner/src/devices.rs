//! Several GPUs: the ensemble groups of a sweep handed out to devices, the longest first to
//! whichever device is free (the online form of `silo_plan::partition_by_cost`, the rule
//! `silo plan --gpus` prices with). Each device runs its groups one after another in a thread
//! of its own; a device whose group fails with a device error takes no more groups and the
//! others take its share. A point's results do not depend on the device that ran it nor on
//! the groups beside it, so the sweep's tables are those of one device.

use crate::error::PointError;
use silo_dem::FailureClass;
use std::collections::VecDeque;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// What one device did.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Lane {
    /// The device's ordinal.
    pub device: usize,
    /// Points it ran (failed ones included).
    pub points: usize,
    /// Their price [particle-steps, settle stages at their limit].
    pub work: u64,
    /// Wall time from the first group it took to the last one's end [s].
    pub seconds: f64,
    /// Whether it failed with a device error (and so took no more groups).
    pub failed: bool,
}

/// Runs one group on one device: `(lane, device, group)` → one result per point.
pub(crate) type RunGroup<'a, T> =
    dyn Fn(usize, usize, &[usize]) -> Vec<Result<T, PointError>> + Sync + 'a;

/// How a sweep's groups are run: `start(n, group)` announces a group whose first point is the
/// `n`-th to start; `run(lane, device, group)` runs it (lane 0 drives the progress bar), one
/// result per point; `report(point, result)` takes each result as it comes; `stop()` ends the
/// hand-out (a signal). With several devices a failed point's message names its device.
pub(crate) struct Work<'a, T> {
    pub groups: &'a [Vec<usize>],
    pub costs: &'a [u64],
    pub devices: &'a [usize],
    pub stop: &'a (dyn Fn() -> bool + Sync),
    pub start: &'a (dyn Fn(usize, &[usize]) + Sync),
    pub run: &'a RunGroup<'a, T>,
}

/// Runs `w`'s groups on its devices; returns what each device did and the groups nobody ran
/// (every device failed before them, or `stop()`), in hand-out order.
pub(crate) fn share_out<T: Send>(
    w: &Work<'_, T>,
    report: &mut (dyn FnMut(usize, Result<T, PointError>) + Send),
) -> (Vec<Lane>, Vec<usize>) {
    let several = w.devices.len() > 1;
    let mut order: Vec<usize> = (0..w.groups.len()).collect();
    if several {
        // Stable: equal costs keep point order.
        order.sort_by_key(|&g| std::cmp::Reverse(w.costs[g]));
    }
    let queue = Mutex::new(order.into_iter().collect::<VecDeque<usize>>());
    let started = AtomicUsize::new(0);
    let announce = Mutex::new(());
    let report = Mutex::new(report);
    let lanes: Vec<Lane> = std::thread::scope(|scope| {
        let handles: Vec<_> = w
            .devices
            .iter()
            .enumerate()
            .map(|(lane, &device)| {
                let (queue, started, announce, report) = (&queue, &started, &announce, &report);
                scope.spawn(move || {
                    let mut me = Lane {
                        device,
                        points: 0,
                        work: 0,
                        seconds: 0.0,
                        failed: false,
                    };
                    let clock = Instant::now();
                    while !(w.stop)() {
                        let next = queue.lock().unwrap_or_else(|p| p.into_inner()).pop_front();
                        let Some(g) = next else { break };
                        let group = &w.groups[g];
                        {
                            // A group's lines together, numbered in the order groups start.
                            let _one = announce.lock().unwrap_or_else(|p| p.into_inner());
                            (w.start)(started.fetch_add(group.len(), Ordering::SeqCst), group);
                        }
                        let results = (w.run)(lane, device, group);
                        let failed = results.iter().any(|r| {
                            r.as_ref()
                                .is_err_and(|e| e.class == Some(FailureClass::Device))
                        });
                        for (&k, mut result) in group.iter().zip(results) {
                            if several && let Err(err) = &mut result {
                                err.message = format!("GPU {device}: {}", err.message);
                            }
                            (report.lock().unwrap_or_else(|p| p.into_inner()))(k, result);
                        }
                        me.points += group.len();
                        me.work += w.costs[g];
                        me.seconds = clock.elapsed().as_secs_f64();
                        if several && failed {
                            me.failed = true;
                            break;
                        }
                    }
                    me
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    let left = queue
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .collect();
    (lanes, left)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(class: FailureClass) -> PointError {
        PointError {
            message: "boom".into(),
            class: Some(class),
        }
    }

    /// Runs `groups` (costs 1, 2, …) on `devices`; `fails(device, group)` says which runs fail
    /// with a device error. Returns the points reported (point, device or error text) in point
    /// order, the lanes and the leftovers.
    type Reported = Vec<(usize, Result<usize, String>)>;

    fn run(
        groups: &[Vec<usize>],
        devices: &[usize],
        fails: &(dyn Fn(usize, &[usize]) -> bool + Sync),
    ) -> (Reported, Vec<Lane>, Vec<usize>) {
        // Every device takes a group before any finishes one (so that each gets a share
        // however the threads are scheduled; at most 5 s).
        let took = AtomicUsize::new(0);
        let gate = |_: usize| {
            took.fetch_add(1, Ordering::SeqCst);
            let t = Instant::now();
            while took.load(Ordering::SeqCst) < devices.len().min(groups.len())
                && t.elapsed().as_secs() < 5
            {
                std::thread::yield_now();
            }
        };
        let costs: Vec<u64> = groups.iter().map(|g| g.len() as u64 * 10).collect();
        let starts = Mutex::new(Vec::new());
        let work = Work {
            groups,
            costs: &costs,
            devices,
            stop: &|| false,
            start: &|n, g| starts.lock().unwrap().push((n, g.len())),
            run: &|_, device, g| {
                gate(device);
                g.iter()
                    .map(|_| {
                        if fails(device, g) {
                            Err(err(FailureClass::Device))
                        } else {
                            Ok(device)
                        }
                    })
                    .collect()
            },
        };
        let mut got = Vec::new();
        let (lanes, left) = share_out(&work, &mut |k, r| {
            got.push((k, r.map_err(|e| e.message)));
        });
        got.sort_by_key(|g| g.0);
        // Announcements number the points without gaps or repeats.
        let mut s = starts.into_inner().unwrap();
        s.sort();
        let mut next = 0;
        for (n, len) in s {
            assert_eq!(n, next);
            next += len;
        }
        (got, lanes, left)
    }

    #[test]
    fn one_device_runs_every_group_in_point_order() {
        let groups = vec![vec![0, 1], vec![2], vec![3, 4]];
        let (got, lanes, left) = run(&groups, &[3], &|_, _| false);
        assert!(left.is_empty());
        assert_eq!(got.len(), 5);
        assert!(got.iter().all(|(_, r)| r == &Ok(3)));
        assert_eq!(lanes.len(), 1);
        assert_eq!(
            (lanes[0].points, lanes[0].work, lanes[0].failed),
            (5, 50, false)
        );
        // One device: a device error does not stop it (each group reports its own error),
        // and the message is not prefixed.
        let (got, lanes, _) = run(&groups, &[0], &|_, g| g.len() == 1);
        assert_eq!(got[2].1, Err("boom".to_string()));
        assert_eq!(got[3].1, Ok(0));
        assert!(!lanes[0].failed);
    }

    #[test]
    fn several_devices_share_the_groups_and_a_failed_one_drops_out() {
        let groups: Vec<Vec<usize>> = (0..12).map(|k| vec![2 * k, 2 * k + 1]).collect();
        let (got, lanes, left) = run(&groups, &[0, 1, 2], &|_, _| false);
        assert!(left.is_empty());
        assert_eq!(got.len(), 24);
        assert_eq!(lanes.iter().map(|l| l.points).sum::<usize>(), 24);
        // Device 1 fails on the first group it takes: that group's points fail, naming the
        // device; it takes no more; the other devices run everything else.
        let (got, lanes, left) = run(&groups, &[0, 1, 2], &|d, _| d == 1);
        assert!(left.is_empty());
        let failed: Vec<_> = got.iter().filter(|(_, r)| r.is_err()).collect();
        assert_eq!(failed.len(), 2, "{got:?}");
        assert!(
            failed
                .iter()
                .all(|(_, r)| r == &Err("GPU 1: boom".to_string()))
        );
        assert!(got.iter().all(|(_, r)| r.is_err() || r != &Ok(1)));
        let one = lanes.iter().find(|l| l.device == 1).unwrap();
        assert!(one.failed && one.points == 2, "{one:?}");
        // Every device fails: what nobody could run comes back.
        let (got, lanes, left) = run(&groups, &[0, 1], &|_, _| true);
        assert_eq!(lanes.iter().filter(|l| l.failed).count(), 2);
        assert_eq!(got.len(), 4);
        assert_eq!(left.len(), 10);
    }

    #[test]
    fn the_longest_groups_go_first() {
        // Costs 10 × size: the three-point group is handed out first.
        let groups = vec![vec![0], vec![1, 2, 3], vec![4, 5]];
        let costs = vec![10, 30, 20];
        let order = Mutex::new(Vec::new());
        let work = Work {
            groups: &groups,
            costs: &costs,
            devices: &[0, 0],
            stop: &|| false,
            start: &|_, g| order.lock().unwrap().push(g[0]),
            run: &|_, _, g| {
                std::thread::sleep(std::time::Duration::from_millis(20));
                g.iter().map(|_| Ok(())).collect()
            },
        };
        let (_, left) = share_out(&work, &mut |_, _| {});
        assert!(left.is_empty());
        let o = order.into_inner().unwrap();
        assert_eq!(
            &o[..2]
                .iter()
                .copied()
                .collect::<std::collections::BTreeSet<_>>(),
            &[1, 4].into_iter().collect()
        );
        assert_eq!(o[2], 0);
    }
}
