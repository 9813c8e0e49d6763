//! The schedule order of the step kernels (SILO_CUDA_ORDER): which grain each thread of
//! `dem_step` (and its lanes variants) and `dem_build` takes.
//!
//! In index order a block of 128 threads steps 128 grains of consecutive indices: in a lattice
//! fill (silo_dem::init::hex_lattice, rows filling upward) that is one strip of a row, or less,
//! so most of each grain's partners (the rows above and below) are stepped by other blocks on
//! other multiprocessors and their predictor rows come from L2. In schedule order each silo's
//! grains are taken tile by tile — a tile a patch of neighbouring cells of the silo's grid that
//! holds about a block's worth of grains, twice as wide as high — and within a tile row by row,
//! by index within a row, so a warp still reads its own rows in runs of consecutive grains.
//! Which thread does a grain's work changes, never the work (the kernels' results are the same
//! bits in any order), so the order is only a speed choice: it is made once, from the positions
//! an ensemble is assembled with (upload and compaction), and stays right however the grains
//! move afterwards, only less local.

use crate::abi::SiloParams;

/// Grains a tile of the schedule order holds, about: the step kernels' block.
pub(super) const TILE_GRAINS: usize = 128;

/// The schedule order of an ensemble's grains: entry t is the grain thread t steps. `params`
/// are the silos' constants as uploaded (their grids and grain ranges), `pos` the grains'
/// centres (x, z interleaved, in cm), `tile` the grains a tile should hold. Each silo's grains
/// keep its own range of entries, so the order is a permutation within each silo.
pub(super) fn schedule_order(params: &[SiloParams], pos: &[f64], tile: usize) -> Vec<u32> {
    let n = pos.len() / 2;
    let mut order = Vec::with_capacity(n);
    for p in params {
        let (g0, count) = (p.grain0 as usize, p.count as usize);
        let (nx, nz) = (p.nx.max(1) as i64, p.nz.max(1) as i64);
        // The cell of each grain, as dem.cu's cell_of clamps it (a non-finite centre: cell 0).
        let cell = |i: usize| -> (i64, i64) {
            let cx = (pos[2 * i] / p.cell_w).floor() as i64;
            let cz = ((pos[2 * i + 1] - p.z_lo) / p.cell_h).floor() as i64;
            (cx.clamp(0, nx - 1), cz.clamp(0, nz - 1))
        };
        let cells: Vec<(i64, i64)> = (g0..g0 + count).map(cell).collect();
        let (lo, hi) = cells.iter().fold((i64::MAX, i64::MIN), |(lo, hi), c| {
            (lo.min(c.1), hi.max(c.1))
        });
        let rows = if count == 0 { 1 } else { hi - lo + 1 };
        // Grains a cell of the occupied rows, then the tile's height and width in cells.
        let density = (count as f64 / (rows * nx) as f64).max(1e-9);
        let cells_a_tile = tile as f64 / density;
        let mut th = ((cells_a_tile / 2.0).sqrt().round() as i64).max(1);
        let tw = ((cells_a_tile / th as f64).round() as i64).clamp(1, nx);
        if tw == nx {
            // A silo narrower than a tile: tiles of whole rows.
            th = ((cells_a_tile / nx as f64).round() as i64).max(1);
        }
        let tiles_x = (nx + tw - 1) / tw;
        let mut local: Vec<u32> = (0..count as u32).collect();
        local.sort_by_key(|&k| {
            let (cx, cz) = cells[k as usize];
            (((cz - lo) / th) * tiles_x + cx / tw, cz, k)
        });
        order.extend(local.into_iter().map(|k| g0 as u32 + k));
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Silo constants for a grid of `nx` × `nz` cells of side `cell` from z = 0, holding grains
    /// `grain0` … `grain0 + count`.
    fn silo(nx: i32, nz: i32, cell: f64, grain0: i32, count: i32) -> SiloParams {
        SiloParams {
            nx,
            nz,
            cell_w: cell,
            cell_h: cell,
            z_lo: 0.0,
            grain0,
            count,
            ..SiloParams::default()
        }
    }

    /// A hexagonal lattice of `count` grains of spacing `s`, `per_row` a row, rows filling
    /// upward from z = s/2 (as silo_dem::init::hex_lattice lays a fill), offset by `x0`.
    fn lattice(count: usize, per_row: usize, s: f64, x0: f64) -> Vec<f64> {
        (0..count)
            .flat_map(|i| {
                let (row, k) = (i / per_row, i % per_row);
                let shift = if row % 2 == 1 { 0.5 * s } else { 0.0 };
                [
                    x0 + 0.5 * s + shift + k as f64 * s,
                    0.5 * s + row as f64 * s * 0.75f64.sqrt(),
                ]
            })
            .collect()
    }

    /// Of the pairs of grains closer than `reach`, the fraction whose two grains are stepped
    /// by the same block of `block` threads under `order`.
    fn pairs_in_one_block(pos: &[f64], order: &[u32], block: usize, reach: f64) -> f64 {
        let n = pos.len() / 2;
        let mut block_of = vec![0usize; n];
        for (t, &i) in order.iter().enumerate() {
            block_of[i as usize] = t / block;
        }
        let (mut near, mut same) = (0usize, 0usize);
        for i in 0..n {
            for j in i + 1..n {
                let (dx, dz) = (pos[2 * j] - pos[2 * i], pos[2 * j + 1] - pos[2 * i + 1]);
                if dx * dx + dz * dz < reach * reach {
                    near += 1;
                    same += (block_of[i] == block_of[j]) as usize;
                }
            }
        }
        same as f64 / near as f64
    }

    #[test]
    fn the_order_is_a_permutation_within_each_silo() {
        // Two silos side by side in the arrays: 1 000 grains 40 a row, 700 grains 25 a row.
        let (s, cell) = (0.22, 0.25);
        let mut pos = lattice(1000, 40, s, 0.0);
        pos.extend(lattice(700, 25, s, 0.0));
        let params = [silo(36, 40, cell, 0, 1000), silo(23, 40, cell, 1000, 700)];
        let order = schedule_order(&params, &pos, TILE_GRAINS);
        assert_eq!(order.len(), 1700);
        let mut seen = order.clone();
        seen.sort_unstable();
        assert!(seen.iter().enumerate().all(|(k, &i)| i as usize == k));
        assert!(order[..1000].iter().all(|&i| i < 1000));
        assert!(order[1000..].iter().all(|&i| i >= 1000));
        assert_ne!(
            &order[..1000],
            &seen[..1000],
            "the order is the index order"
        );
    }

    #[test]
    fn a_block_of_the_order_holds_more_of_its_grains_partners_than_one_of_indices() {
        // A 4 800-grain lattice 400 grains a row (as wide as one column of the 1 024 000-grain
        // bench): in index order a block of 128 is a strip of a third of a row, so most of its
        // grains' partners (the rows above and below) are in other blocks.
        let (s, cell) = (0.22, 0.25);
        let pos = lattice(4800, 400, s, 0.0);
        let params = [silo(353, 20, cell, 0, 4800)];
        let order = schedule_order(&params, &pos, TILE_GRAINS);
        let index: Vec<u32> = (0..4800).collect();
        let reach = 1.2 * s;
        let (by_index, by_tiles) = (
            pairs_in_one_block(&pos, &index, TILE_GRAINS, reach),
            pairs_in_one_block(&pos, &order, TILE_GRAINS, reach),
        );
        assert!(
            by_tiles > 0.75 && by_tiles > 2.0 * by_index,
            "pairs within a block: {by_tiles:.3} in schedule order, {by_index:.3} in index order"
        );
        // Within a tile's row the grains keep index order: most neighbours in the order are
        // neighbours in index too, so a warp's own reads stay runs of consecutive grains.
        let runs = order.windows(2).filter(|w| w[1] == w[0] + 1).count();
        assert!(
            runs > 3600,
            "{runs} of 4 799 steps in the order are to the next index"
        );
    }

    #[test]
    fn odd_positions_and_narrow_silos_are_ordered_without_panicking() {
        let mut pos = lattice(300, 5, 0.22, 0.0);
        pos[10] = f64::NAN;
        pos[21] = f64::INFINITY;
        pos[33] = -1e300;
        let params = [silo(4, 100, 0.25, 0, 300), silo(1, 1, 0.25, 300, 0)];
        let order = schedule_order(&params, &pos, TILE_GRAINS);
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..300).collect::<Vec<u32>>());
    }
}
