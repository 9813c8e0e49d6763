//! Ensemble grouping: which sweep points step together as one set of arrays and launches, no
//! more grains a group than the GPUs' free memory holds.

use silo_plan::Plan;

/// Most grains in one ensemble group when `ensemble` is 0 (automatic), where the cards' memory
/// allows as many ([`memory_group_grains`]).
pub const AUTO_GROUP_GRAINS: usize = 4_000_000;

/// Share of a card's free memory the ensembles run on it may take: the rest is left for the
/// driver's own growth (graphs, modules) and other processes.
pub const MEMORY_SHARE: f64 = 0.8;

/// Most grains one ensemble group may hold on the run's GPUs: [`MEMORY_SHARE`] of the smallest
/// lane's share of its card's free memory [bytes] over `bytes_per_grain` (at least one grain;
/// `usize::MAX` where no card says). `lanes` has one ordinal per ensemble run at
/// once (a card named twice in `--gpus` shares its memory between two); `free(d)` is card
/// `d`'s free memory, None where the driver would not say (no bound from that card).
pub fn memory_group_grains(
    lanes: &[usize],
    free: &dyn Fn(usize) -> Option<usize>,
    bytes_per_grain: usize,
) -> usize {
    let mut cap = usize::MAX;
    for &d in lanes {
        let sharing = lanes.iter().filter(|&&o| o == d).count();
        if let Some(bytes) = free(d) {
            let grains = MEMORY_SHARE * bytes as f64 / sharing as f64 / bytes_per_grain as f64;
            cap = cap.min((grains.floor() as usize).max(1));
        }
    }
    cap
}

/// Which points run together: groups of points sharing a time step, in point order, when an
/// ensemble applies (see `--ensemble`: 0 automatic, K at most K points a group); otherwise one
/// point a group. No group holds more than `max_grains` grains (the cards' memory,
/// [`memory_group_grains`]), nor, when automatic, more than [`AUTO_GROUP_GRAINS`]; a point
/// that alone has more runs alone.
/// `gpu`: whether the run's points go to CUDA.
/// `fresh(k)`: whether point `k` starts afresh (one resumed from a checkpoint runs alone).
pub fn ensemble_groups(
    plans: &[Plan],
    points: &[usize],
    ensemble: usize,
    gpu: bool,
    max_grains: usize,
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
                    g.2 + p.grains.count <= max_grains.min(AUTO_GROUP_GRAINS)
                } else {
                    g.2 + p.grains.count <= max_grains && g.1.len() < ensemble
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
            ensemble_groups(&plans, &all, 0, false, usize::MAX, &fresh),
            [[0], [1], [2], [3], [4]]
        );
        assert_eq!(
            ensemble_groups(&plans, &all, 0, true, usize::MAX, &fresh),
            vec![vec![0, 1, 3, 4], vec![2]]
        );
        assert_eq!(
            ensemble_groups(&plans, &all, 2, true, usize::MAX, &fresh),
            vec![vec![0, 1], vec![2], vec![3, 4]]
        );
        // A point resumed from a checkpoint runs alone, and nothing joins it.
        let resumed = |k| k != 1;
        assert_eq!(
            ensemble_groups(&plans, &all, 0, true, usize::MAX, &resumed),
            vec![vec![0, 3, 4], vec![1], vec![2]]
        );
        assert_eq!(
            ensemble_groups(&plans, &all, 1, true, usize::MAX, &fresh).len(),
            5
        );
    }

    #[test]
    fn groups_hold_no_more_grains_than_the_cards_memory_allows() {
        // Paper points of 100…104 grains, one time step.
        let plans: Vec<Plan> = (0..5).map(|k| Plan::paper(100 + k, 1)).collect();
        let all: Vec<usize> = (0..5).collect();
        let fresh = |_| true;
        // 100 + 101 = 201 fits 205; the third would not.
        assert_eq!(
            ensemble_groups(&plans, &all, 0, true, 205, &fresh),
            vec![vec![0, 1], vec![2, 3], vec![4]]
        );
        // An explicit count is a most, the memory still binds.
        assert_eq!(
            ensemble_groups(&plans, &all, 4, true, 310, &fresh),
            vec![vec![0, 1, 2], vec![3, 4]]
        );
        // A point larger than the bound runs alone, and the others still group.
        assert_eq!(
            ensemble_groups(&plans, &all, 0, true, 100, &fresh),
            vec![vec![0], vec![1], vec![2], vec![3], vec![4]]
        );
        // Without a memory bound an explicit count alone decides (no 4-million-grain cap).
        let big: Vec<Plan> = (0..3).map(|k| Plan::paper(3_000_000, k)).collect();
        let three: Vec<usize> = (0..3).collect();
        assert_eq!(
            ensemble_groups(&big, &three, 3, true, usize::MAX, &fresh),
            vec![vec![0, 1, 2]]
        );
        assert_eq!(
            ensemble_groups(&big, &three, 0, true, usize::MAX, &fresh).len(),
            3
        );
    }

    #[test]
    fn the_memory_bound_is_the_smallest_share_of_a_card() {
        const GIB: usize = 1 << 30;
        let free = |d: usize| match d {
            0 => Some(80 * GIB),
            1 => Some(40 * GIB),
            _ => None,
        };
        let per_grain = 1024;
        let grains = |gib: usize| (MEMORY_SHARE * (gib * GIB) as f64 / per_grain as f64) as usize;
        assert_eq!(memory_group_grains(&[0], &free, per_grain), grains(80));
        // The smaller card bounds every group (groups go to whichever card is free).
        assert_eq!(memory_group_grains(&[0, 1], &free, per_grain), grains(40));
        // A card named twice runs two ensembles at once: each gets half.
        assert_eq!(memory_group_grains(&[0, 0], &free, per_grain), grains(40));
        assert_eq!(
            memory_group_grains(&[1, 1, 0], &free, per_grain),
            grains(20)
        );
        // A card that does not say bounds nothing.
        assert_eq!(memory_group_grains(&[2], &free, per_grain), usize::MAX);
        assert_eq!(memory_group_grains(&[2, 1], &free, per_grain), grains(40));
        // A card with next to nothing free still lets a point run alone.
        assert_eq!(memory_group_grains(&[0], &|_| Some(10), per_grain), 1);
    }
}
