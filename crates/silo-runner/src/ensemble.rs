//! Ensemble grouping: which sweep points step together as one set of arrays and launches.

use silo_plan::Plan;

/// Most grains in one ensemble group when `ensemble` is 0 (automatic).
pub const AUTO_GROUP_GRAINS: usize = 4_000_000;

/// Which points run together: groups of points sharing a time step, in point order, when an
/// ensemble applies (see `--ensemble`); otherwise one point a group.
/// `gpu`: whether the run's points go to CUDA.
/// `fresh(k)`: whether point `k` starts afresh (one resumed from a checkpoint runs alone).
pub fn ensemble_groups(
    plans: &[Plan],
    points: &[usize],
    ensemble: usize,
    gpu: bool,
    fresh: &dyn Fn(usize) -> bool,
) -> Vec<Vec<usize>> {
    let alone = || points.iter().map(|&k| vec![k]).collect();
    if points.len() < 2 || ensemble == 1 || (ensemble == 0 && !gpu) {
        return alone();
    }
    let mut groups: Vec<(f64, Vec<usize>, usize)> = Vec::new();
    for &k in points {
        if !fresh(k) {
            groups.push((f64::NAN, vec![k], 0)); // NaN: no later point joins it
            continue;
        }
        let p = &plans[k];
        let dt = p.integrator.dt;
        let fits = |g: &(f64, Vec<usize>, usize)| {
            g.0 == dt
                && if ensemble == 0 {
                    g.2 + p.grains.count <= AUTO_GROUP_GRAINS
                } else {
                    g.1.len() < ensemble
                }
        };
        match groups.iter_mut().rev().find(|g| fits(g)) {
            Some(g) => {
                g.1.push(k);
                g.2 += p.grains.count;
            }
            None => groups.push((dt, vec![k], p.grains.count)),
        }
    }
    groups.into_iter().map(|g| g.1).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_group_by_time_step_up_to_the_limit() {
        let mut plans: Vec<Plan> = (0..5).map(|k| Plan::paper(100 + k, 1)).collect();
        plans[2].integrator.dt *= 2.0;
        let all: Vec<usize> = (0..5).collect();
        let fresh = |_| true;
        // On the CPU, automatic means one at a time; on CUDA, by time step.
        assert_eq!(
            ensemble_groups(&plans, &all, 0, false, &fresh),
            [[0], [1], [2], [3], [4]]
        );
        assert_eq!(
            ensemble_groups(&plans, &all, 0, true, &fresh),
            vec![vec![0, 1, 3, 4], vec![2]]
        );
        assert_eq!(
            ensemble_groups(&plans, &all, 2, true, &fresh),
            vec![vec![0, 1], vec![2], vec![3, 4]]
        );
        // A point resumed from a checkpoint runs alone, and nothing joins it.
        let resumed = |k| k != 1;
        assert_eq!(
            ensemble_groups(&plans, &all, 0, true, &resumed),
            vec![vec![0, 3, 4], vec![1], vec![2]]
        );
        assert_eq!(ensemble_groups(&plans, &all, 1, true, &fresh).len(), 5);
    }
}
