//! Neighbour search: a cell grid binned by counting sort, feeding a Verlet list with a fixed
//! number of slots per grain. The list keeps every pair closer than R_i + R_j + skin and is
//! rebuilt when some grain has moved more than half the skin since the last build, so no
//! contact can be missed between builds.
//!
//! Each grain's neighbours are stored sorted by index. Forces are summed in slot order, so the
//! summation order is canonical: it does not depend on when the list was rebuilt, on the grid,
//! or on the thread count. The tangential history ζ of a pair lives in the slot and is carried
//! across rebuilds by looking the partner up among the grain's previous slots.

use crate::error::{DemError, Result};
use rayon::prelude::*;

/// Neighbour slots per grain. In 2D a disk touches at most ~7 others even with ΔR/R_ave = 0.2;
/// twelve leaves room for the skin shell and strong polydispersity.
pub const SLOTS: usize = 12;

/// Grains processed per parallel task. Fixed, so that per-chunk reductions do not depend on
/// the thread count.
pub const CHUNK: usize = 128;

/// Verlet list with per-slot contact history.
#[derive(Debug, Clone, Default)]
pub struct NeighborList {
    /// Partner indices, `SLOTS` per grain; the first `len[i]` are valid, ascending.
    pub ids: Vec<u32>,
    /// Number of valid slots per grain.
    pub len: Vec<u32>,
    /// Tangential spring ζ per slot [cm].
    pub zeta: Vec<f64>,
    /// Positions at the last build [cm].
    pub ref_pos: Vec<[f64; 2]>,
    /// Per grain, the number of its slots whose partner has a lower index (those come first:
    /// slots are ascending). Each pair (i, j), i < j, is *owned* by i: it is one of i's last
    /// `len[i] − lower[i]` slots.
    pub lower: Vec<u32>,
    /// Per slot (i, s), the slot of i in its partner's list: pair (i, j) is slot `s` of i and
    /// slot `mirror[i·SLOTS + s]` of j (the list is symmetric).
    pub mirror: Vec<u8>,
    /// Per slot (i, s), where pair (i, j)'s record lives in a per-pair array: pairs are
    /// numbered densely within each chunk of `CHUNK` grains by their owner, from
    /// `chunk · CHUNK · SLOTS` on, so a pass over a chunk's owned pairs writes a contiguous
    /// run and the array's chunks can be handed to threads whole.
    pub pair_at: Vec<u32>,
    old_ids: Vec<u32>,
    old_len: Vec<u32>,
    old_zeta: Vec<f64>,
    cell_of: Vec<u32>,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
    cell_fill: Vec<u32>,
    /// Number of builds so far (diagnostics).
    pub builds: u64,
}

/// Geometry of the binning grid of one build.
#[derive(Debug, Clone, Copy)]
struct Grid {
    nx: usize,
    nz: usize,
    cw: f64,
    ch: f64,
    z_lo: f64,
}

impl Grid {
    #[inline]
    fn cell(&self, p: [f64; 2]) -> (usize, usize) {
        let cx = ((p[0] / self.cw).floor().max(0.0) as usize).min(self.nx - 1);
        let cz = (((p[1] - self.z_lo) / self.ch).floor().max(0.0) as usize).min(self.nz - 1);
        (cx, cz)
    }
}

impl NeighborList {
    /// An empty list for `n` grains (call [`NeighborList::build`] before use).
    pub fn new(n: usize) -> NeighborList {
        NeighborList {
            ids: vec![0; n * SLOTS],
            len: vec![0; n],
            zeta: vec![0.0; n * SLOTS],
            ref_pos: vec![[0.0; 2]; n],
            lower: vec![0; n],
            mirror: vec![0; n * SLOTS],
            pair_at: vec![0; n * SLOTS],
            old_ids: vec![0; n * SLOTS],
            old_len: vec![0; n],
            old_zeta: vec![0.0; n * SLOTS],
            cell_of: vec![0; n],
            cell_start: Vec::new(),
            cell_items: vec![0; n],
            cell_fill: Vec::new(),
            builds: 0,
        }
    }

    /// Rebuilds the list for positions `pos` and radii `radius` in a silo of width `width`,
    /// carrying ζ over for pairs that stay listed. `base_z` bounds the region from below:
    /// a grain more than one radius under the base or outside the walls has escaped.
    #[allow(clippy::too_many_arguments)]
    pub fn build(
        &mut self,
        pos: &[[f64; 2]],
        radius: &[f64],
        width: f64,
        base_z: f64,
        radius_max: f64,
        skin: f64,
        step: u64,
    ) -> Result<()> {
        let n = pos.len();
        if n == 0 {
            return Ok(());
        }
        // Bounds and escape checks, in index order so the reported grain is deterministic.
        let mut z_lo = f64::INFINITY;
        let mut z_hi = f64::NEG_INFINITY;
        for (i, p) in pos.iter().enumerate() {
            let r = radius[i];
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(DemError::NonFinite {
                    step,
                    grain: i,
                    what: "a non-finite position".into(),
                });
            }
            let inside = p[0] >= -r && p[0] <= width + r && p[1] >= base_z - r;
            if !inside {
                return Err(DemError::Escaped {
                    step,
                    grain: i,
                    x: p[0],
                    z: p[1],
                });
            }
            z_lo = z_lo.min(p[1]);
            z_hi = z_hi.max(p[1]);
        }
        let cell = 2.0 * radius_max + skin;
        let nx = ((width / cell).floor() as usize).max(1);
        let nz = (((z_hi - z_lo) / cell).floor() as usize) + 1;
        // A grain flung far above the pile would make the grid huge: refuse rather than
        // allocate without bound (a 2D pile of n grains spans at most ~n cells).
        if nz > 4 * n + 64 {
            let grain = pos.iter().position(|p| p[1] == z_hi).unwrap_or(0);
            return Err(DemError::Escaped {
                step,
                grain,
                x: pos[grain][0],
                z: z_hi,
            });
        }
        let grid = Grid {
            nx,
            nz,
            cw: width / nx as f64,
            ch: cell,
            z_lo,
        };

        // Counting sort of grains into cells (stable: index order within a cell).
        let ncell = nx * nz;
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        for (i, p) in pos.iter().enumerate() {
            let (cx, cz) = grid.cell(*p);
            let c = (cz * nx + cx) as u32;
            self.cell_of[i] = c;
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..ncell {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.cell_fill.clear();
        self.cell_fill.extend_from_slice(&self.cell_start[..ncell]);
        for i in 0..n {
            let c = self.cell_of[i] as usize;
            self.cell_items[self.cell_fill[c] as usize] = i as u32;
            self.cell_fill[c] += 1;
        }

        std::mem::swap(&mut self.ids, &mut self.old_ids);
        std::mem::swap(&mut self.len, &mut self.old_len);
        std::mem::swap(&mut self.zeta, &mut self.old_zeta);
        let (old_ids, old_len, old_zeta) = (&self.old_ids, &self.old_len, &self.old_zeta);
        let (cell_start, cell_items) = (&self.cell_start, &self.cell_items);

        self.ids
            .par_chunks_mut(SLOTS * CHUNK)
            .zip(self.zeta.par_chunks_mut(SLOTS * CHUNK))
            .zip(self.len.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(chunk, ((ids, zeta), len))| {
                for (k, l) in len.iter_mut().enumerate() {
                    let i = chunk * CHUNK + k;
                    let p = pos[i];
                    let ri = radius[i];
                    let (cx, cz) = grid.cell(p);
                    let mut found = [0u32; SLOTS];
                    let mut count = 0usize;
                    for qz in cz.saturating_sub(1)..=(cz + 1).min(grid.nz - 1) {
                        for qx in cx.saturating_sub(1)..=(cx + 1).min(grid.nx - 1) {
                            let c = qz * grid.nx + qx;
                            for &j in
                                &cell_items[cell_start[c] as usize..cell_start[c + 1] as usize]
                            {
                                if j as usize == i {
                                    continue;
                                }
                                let q = pos[j as usize];
                                let (dx, dz) = (q[0] - p[0], q[1] - p[1]);
                                let reach = ri + radius[j as usize] + skin;
                                if dx * dx + dz * dz < reach * reach {
                                    if count < SLOTS {
                                        found[count] = j;
                                    }
                                    count += 1;
                                }
                            }
                        }
                    }
                    *l = count as u32; // may exceed SLOTS: reported below
                    let m = count.min(SLOTS);
                    found[..m].sort_unstable();
                    let slots = &mut ids[k * SLOTS..(k + 1) * SLOTS];
                    let hist = &mut zeta[k * SLOTS..(k + 1) * SLOTS];
                    let old = &old_ids[i * SLOTS..i * SLOTS + (old_len[i] as usize).min(SLOTS)];
                    let old_z = &old_zeta[i * SLOTS..(i + 1) * SLOTS];
                    for s in 0..m {
                        slots[s] = found[s];
                        hist[s] = match old.iter().position(|&o| o == found[s]) {
                            Some(at) => old_z[at],
                            None => 0.0,
                        };
                    }
                }
            });
        if let Some(i) = self.len.iter().position(|&l| l as usize > SLOTS) {
            let count = self.len[i] as usize;
            // Leave a list that is safe to read (the failed run is still observed and saved):
            // at most SLOTS partners per grain, linked.
            for l in &mut self.len {
                *l = (*l).min(SLOTS as u32);
            }
            self.link_pairs();
            return Err(DemError::NeighborOverflow {
                step,
                grain: i,
                count,
                max: SLOTS,
            });
        }
        self.link_pairs();
        self.ref_pos.copy_from_slice(pos);
        self.builds += 1;
        Ok(())
    }

    /// Fills `lower`, `mirror` and `pair_at` from the slots (after a build).
    fn link_pairs(&mut self) {
        let (ids, len) = (&self.ids, &self.len);
        self.mirror
            .par_chunks_mut(SLOTS * CHUNK)
            .zip(self.lower.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(chunk, (mirror, lower))| {
                for (k, low) in lower.iter_mut().enumerate() {
                    let i = chunk * CHUNK + k;
                    let slots = &ids[i * SLOTS..i * SLOTS + len[i] as usize];
                    *low = slots.iter().take_while(|&&j| (j as usize) < i).count() as u32;
                    for (s, &j) in slots.iter().enumerate() {
                        let j = j as usize;
                        let theirs = &ids[j * SLOTS..j * SLOTS + len[j] as usize];
                        // The list is symmetric (the pair criterion and cell adjacency are),
                        // so i is always among j's slots.
                        mirror[k * SLOTS + s] =
                            theirs.iter().position(|&o| o as usize == i).unwrap_or(0) as u8;
                    }
                }
            });
        // Owned slots first (numbered within each chunk), then each partner slot points at
        // its owner's record.
        let lower = &self.lower;
        self.pair_at
            .par_chunks_mut(SLOTS * CHUNK)
            .enumerate()
            .for_each(|(chunk, at)| {
                let mut next = (chunk * CHUNK * SLOTS) as u32;
                for k in 0..at.len() / SLOTS {
                    let i = chunk * CHUNK + k;
                    for slot in &mut at[k * SLOTS + lower[i] as usize..k * SLOTS + len[i] as usize]
                    {
                        *slot = next;
                        next += 1;
                    }
                }
            });
        for i in 0..len.len() {
            for s in 0..lower[i] as usize {
                let j = ids[i * SLOTS + s] as usize;
                let m = self.mirror[i * SLOTS + s] as usize;
                self.pair_at[i * SLOTS + s] = self.pair_at[j * SLOTS + m];
            }
        }
    }

    /// Copies each pair's ζ from its owner's slot (the lower index's) to the partner's slot,
    /// after steps that advanced only the owners' copies (the CPU backend's pair pass).
    pub fn sync_partner_history(&mut self) {
        for i in 0..self.len.len() {
            for s in 0..self.lower[i] as usize {
                let j = self.ids[i * SLOTS + s] as usize;
                let m = self.mirror[i * SLOTS + s] as usize;
                self.zeta[i * SLOTS + s] = self.zeta[j * SLOTS + m];
            }
        }
    }

    /// Looks up ζ of the pair (i, j), if listed.
    pub fn history(&self, i: usize, j: u32) -> Option<f64> {
        let base = i * SLOTS;
        let l = self.len[i] as usize;
        self.ids[base..base + l]
            .iter()
            .position(|&o| o == j)
            .map(|k| self.zeta[base + k])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The list holds exactly the pairs within R_i + R_j + skin (checked against brute force),
    /// symmetric and sorted.
    #[test]
    fn matches_brute_force() {
        let mut pos = Vec::new();
        let mut radius = Vec::new();
        let mut s = 12345u64;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..600 {
            pos.push([0.6 + next() * 18.8, next() * 40.0]);
            radius.push(0.4 + 0.2 * next());
        }
        let mut nl = NeighborList::new(pos.len());
        match nl.build(&pos, &radius, 20.0, 0.0, 0.6, 0.1, 0) {
            Ok(()) => {}
            Err(DemError::NeighborOverflow { .. }) => panic!("random cloud overflowed"),
            Err(e) => panic!("{e}"),
        }
        for i in 0..pos.len() {
            let l = nl.len[i] as usize;
            let listed = &nl.ids[i * SLOTS..i * SLOTS + l];
            assert!(listed.windows(2).all(|w| w[0] < w[1]));
            let brute: Vec<u32> = (0..pos.len() as u32)
                .filter(|&j| {
                    let j = j as usize;
                    j != i && {
                        let (dx, dz) = (pos[j][0] - pos[i][0], pos[j][1] - pos[i][1]);
                        let reach = radius[i] + radius[j] + 0.1;
                        dx * dx + dz * dz < reach * reach
                    }
                })
                .collect();
            assert_eq!(listed, &brute[..], "grain {i}");
            let lower = nl.lower[i] as usize;
            assert!(listed[..lower].iter().all(|&j| (j as usize) < i));
            assert!(listed[lower..].iter().all(|&j| (j as usize) > i));
            for (s, &j) in listed.iter().enumerate() {
                let m = nl.mirror[i * SLOTS + s] as usize;
                assert_eq!(
                    nl.ids[j as usize * SLOTS + m] as usize,
                    i,
                    "mirror of ({i}, {j})"
                );
                assert!(m < nl.len[j as usize] as usize);
                assert_eq!(
                    nl.pair_at[i * SLOTS + s],
                    nl.pair_at[j as usize * SLOTS + m],
                    "one record per pair"
                );
            }
        }
    }

    /// Too many partners for the slots is an error that leaves a list safe to read.
    #[test]
    fn overflow_is_reported_and_the_list_stays_readable() {
        // A large disk ringed by 24 small ones, all within reach.
        let mut pos = vec![[10.0, 10.0]];
        let mut radius = vec![0.95];
        for k in 0..24 {
            let a = k as f64 * std::f64::consts::TAU / 24.0;
            pos.push([10.0 + 1.0 * a.cos(), 10.0 + 1.0 * a.sin()]);
            radius.push(0.05);
        }
        let mut nl = NeighborList::new(pos.len());
        let err = nl
            .build(&pos, &radius, 20.0, 0.0, 0.95, 0.1, 3)
            .unwrap_err();
        assert!(matches!(
            err,
            DemError::NeighborOverflow {
                step: 3,
                grain: 0,
                max: SLOTS,
                ..
            }
        ));
        assert!(nl.len.iter().all(|&l| l as usize <= SLOTS));
        for i in 0..pos.len() {
            for s in 0..nl.len[i] as usize {
                let _ = nl.history(i, nl.ids[i * SLOTS + s]);
            }
        }
    }

    #[test]
    fn escaped_grain_is_reported() {
        let pos = vec![[5.0, 1.0], [5.0, -3.0]];
        let mut nl = NeighborList::new(2);
        let err = nl
            .build(&pos, &[0.5, 0.5], 20.0, 0.0, 0.5, 0.1, 7)
            .unwrap_err();
        assert!(matches!(
            err,
            DemError::Escaped {
                step: 7,
                grain: 1,
                ..
            }
        ));
    }
}
