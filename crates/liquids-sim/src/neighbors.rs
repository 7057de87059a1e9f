//! Fixed-radius neighbour search on a sorted uniform grid (cell size = the radius for
//! [`Neighbors::build`], half of it for [`Neighbors::map_neighborhoods`]).
//!
//! Particles are sorted by cell key (ties by index, so the order is unique); the cells of one
//! `(y, z)` row have consecutive keys, so the 27 neighbouring cells are 9 contiguous key ranges,
//! each found by binary search (125 cells in 25 ranges with half-radius cells). `build`'s lists
//! are stored flat (CSR); `map_neighborhoods` hands each to a function instead. Every list is in a fixed order, so
//! sums over neighbours are bitwise reproducible whatever the thread count. On x86-64 the
//! candidates are tested four at a time (SSE): the search was 15 % of a default-preset pour's
//! time one candidate at a time (measured with `perf`).

use glam::Vec3;
use rayon::prelude::*;

const OFF: i64 = 1 << 20;
const SPAN: i64 = 1 << 21;

/// The cell of `p` for cells of `1 / inv` (m), kept `reach` cells inside the key's span.
fn cell_of(p: Vec3, inv: f32, reach: i64) -> [i64; 3] {
    let (lo, hi) = (-OFF + reach, OFF - 1 - reach);
    [
        ((p.x * inv).floor() as i64).clamp(lo, hi),
        ((p.y * inv).floor() as i64).clamp(lo, hi),
        ((p.z * inv).floor() as i64).clamp(lo, hi),
    ]
}

fn key(c: [i64; 3]) -> i64 {
    ((c[2] + OFF) * SPAN + (c[1] + OFF)) * SPAN + (c[0] + OFF)
}

/// Neighbour lists of all particles within a radius.
#[derive(Clone, Debug, Default)]
pub struct Neighbors {
    /// `offsets[i]..offsets[i + 1]` indexes `indices` for particle `i`.
    pub offsets: Vec<u32>,
    /// Neighbour indices, excluding the particle itself.
    pub indices: Vec<u32>,
}

impl Neighbors {
    /// The neighbours of particle `i`.
    #[inline]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// Builds the lists of all pairs closer than `radius` (m).
    pub fn build(positions: &[Vec3], radius: f32) -> Neighbors {
        let grid = Grid::new(positions, radius, 1);
        // Per occupied cell: the lists of its particles, one after the other.
        let per_cell: Vec<(Vec<u32>, Vec<u32>)> = (0..grid.cells.len())
            .into_par_iter()
            .map(|c| {
                let (first, end) = (grid.cells[c].1, grid.cells[c].2);
                let mut counts = Vec::with_capacity((end - first) as usize);
                let mut list = Vec::new();
                grid.cell_lists(
                    c,
                    &mut list,
                    |m| grid.sorted[m].1,
                    |_, l| counts.push(l.len() as u32),
                    false,
                );
                (counts, list)
            })
            .collect();
        // Scatter into particle order: each particle's list (the cells' lists run in sorted
        // order) copied into its own slice, in parallel (this was an eighth of the solver's
        // serial time).
        let n = positions.len();
        let sorted = &grid.sorted;
        let mut lists: Vec<&[u32]> = vec![&[]; n];
        let mut k = 0usize;
        for (counts, list) in &per_cell {
            let mut at = 0usize;
            for &c in counts {
                lists[sorted[k].1 as usize] = &list[at..at + c as usize];
                at += c as usize;
                k += 1;
            }
        }
        let mut offsets = Vec::with_capacity(n + 1);
        let mut total = 0u32;
        offsets.push(0);
        for l in &lists {
            total += l.len() as u32;
            offsets.push(total);
        }
        let mut indices = vec![0u32; total as usize];
        split_mut(&mut indices, &offsets)
            .into_par_iter()
            .zip(lists.par_iter())
            .for_each(|(dst, src)| dst.copy_from_slice(src));
        Neighbors { offsets, indices }
    }

    /// `f(i, neighbours)` for every particle `i`, `neighbours` the positions of the particles
    /// closer than `radius` (m) (the particle itself left out), in a fixed order; the
    /// results in particle order.
    ///
    /// Made for wide searches (the liquid surface's kernels search twice their support, 270
    /// neighbours a particle in the bulk):
    /// - the lists are not stored: each is handed to `f` from a buffer that the next reuses
    ///   (storing index lists and copying them into particle order was a third of the search);
    /// - the buffer holds the neighbours' positions, copied from the sorted grid where the
    ///   search reads them, so `f` does not gather them from `positions` at random;
    /// - the cells are half the radius, and each particle skips the rows of cells that its
    ///   sphere misses: about 860 candidates tested a bulk particle instead of 1,730 with cells
    ///   of the radius (27 of them, 64 particles each at the solver's spacing and twice its
    ///   support).
    ///
    /// Each neighbourhood holds the same particles as [`Neighbors::build`]'s list.
    pub fn map_neighborhoods<T, F>(positions: &[Vec3], radius: f32, f: F) -> Vec<T>
    where
        T: Send,
        F: Fn(usize, &[Vec3]) -> T + Sync,
    {
        let grid = Grid::new(positions, radius, 2);
        let per_cell: Vec<Vec<(u32, T)>> = (0..grid.cells.len())
            .into_par_iter()
            .map_init(Vec::new, |list, c| {
                let (first, end) = (grid.cells[c].1, grid.cells[c].2);
                let mut out = Vec::with_capacity((end - first) as usize);
                grid.cell_lists(
                    c,
                    list,
                    |m| grid.sorted_pos[m],
                    |k, l| {
                        let i = grid.sorted[k].1;
                        out.push((i, f(i as usize, l)));
                    },
                    true,
                );
                out
            })
            .collect();
        let mut slots: Vec<Option<T>> = std::iter::repeat_with(|| None)
            .take(positions.len())
            .collect();
        for (i, t) in per_cell.into_iter().flatten() {
            slots[i as usize] = Some(t);
        }
        // Every particle is in exactly one cell, so every slot is filled.
        slots.into_iter().flatten().collect()
    }
}

/// The sorted grid of one search: particles sorted by cell key, the occupied cells, and the
/// sorted positions (also split by coordinate for the SSE test).
struct Grid {
    /// Cells per radius.
    split: i64,
    /// Cell size (m).
    cell: f32,
    cells_of: Vec<[i64; 3]>,
    /// `(key, particle)`, sorted.
    sorted: Vec<(i64, u32)>,
    /// Runs of equal keys, the occupied cells: `(key, first, end)` into `sorted`.
    cells: Vec<(i64, u32, u32)>,
    sorted_pos: Vec<Vec3>,
    #[cfg(target_arch = "x86_64")]
    coords: [Vec<f32>; 3],
    r2: f32,
}

impl Grid {
    /// The grid of cells `radius / split` (m).
    fn new(positions: &[Vec3], radius: f32, split: i64) -> Grid {
        let cell = radius / split as f32;
        let inv = split as f32 / radius;
        let cells_of: Vec<[i64; 3]> = positions
            .par_iter()
            .map(|p| cell_of(*p, inv, split))
            .collect();
        let mut sorted: Vec<(i64, u32)> = cells_of
            .par_iter()
            .enumerate()
            .map(|(i, c)| (key(*c), i as u32))
            .collect();
        sorted.par_sort_unstable();
        let mut cells: Vec<(i64, u32, u32)> = Vec::new();
        for (k, s) in sorted.iter().enumerate() {
            match cells.last_mut() {
                Some(c) if c.0 == s.0 => c.2 = k as u32 + 1,
                _ => cells.push((s.0, k as u32, k as u32 + 1)),
            }
        }
        let sorted_pos: Vec<Vec3> = sorted.par_iter().map(|s| positions[s.1 as usize]).collect();
        #[cfg(target_arch = "x86_64")]
        let coords = [
            sorted_pos.par_iter().map(|p| p.x).collect(),
            sorted_pos.par_iter().map(|p| p.y).collect(),
            sorted_pos.par_iter().map(|p| p.z).collect(),
        ];
        Grid {
            split,
            cell,
            cells_of,
            sorted,
            cells,
            sorted_pos,
            #[cfg(target_arch = "x86_64")]
            coords,
            r2: radius * radius,
        }
    }

    /// The lists of occupied cell `c`'s particles, found among the contiguous runs (one per
    /// `(y, z)` row) of the `(2 split + 1)^3` surrounding cells: each appended to `list` and
    /// handed to `f(sorted index, list)`; with `reuse`, `list` is cleared after each. With
    /// cells finer than the radius, a particle skips the rows its sphere misses.
    fn cell_lists<E>(
        &self,
        c: usize,
        list: &mut Vec<E>,
        item: impl Fn(usize) -> E,
        mut f: impl FnMut(usize, &[E]),
        reuse: bool,
    ) {
        let (cells, sorted, sorted_pos, r2) =
            (&self.cells, &self.sorted, &self.sorted_pos, self.r2);
        let (_, first, end) = cells[c];
        let cc = self.cells_of[sorted[first as usize].1 as usize];
        let s = self.split;
        // (first, end) into `sorted` and the row's (y, z) cell, per row.
        let mut ranges = Vec::with_capacity(((2 * s + 1) * (2 * s + 1)) as usize);
        for dz in -s..=s {
            for dy in -s..=s {
                let lo = key([cc[0] - s, cc[1] + dy, cc[2] + dz]);
                let hi = key([cc[0] + s, cc[1] + dy, cc[2] + dz]);
                let a = cells.partition_point(|x| x.0 < lo);
                let b = a + cells[a..].partition_point(|x| x.0 <= hi);
                if a < b {
                    ranges.push((
                        cells[a].1 as usize,
                        cells[b - 1].2 as usize,
                        cc[1] + dy,
                        cc[2] + dz,
                    ));
                }
            }
        }
        // The gap from `v` to cell `j`'s slab along one axis, less a margin for the cells'
        // own round-off, so that a row is skipped only where no particle in it can be near.
        let cell = self.cell;
        let gap = |v: f32, j: i64| {
            let (lo, hi) = (j as f32 * cell, (j + 1) as f32 * cell);
            ((lo - v).max(v - hi) - (1e-3 * cell + 1e-6 * v.abs())).max(0.0)
        };
        for k in first as usize..end as usize {
            let p = sorted_pos[k];
            if reuse {
                list.clear();
            }
            let before = list.len();
            for &(a, b, y, z) in &ranges {
                if s > 1 {
                    let (gy, gz) = (gap(p.y, y), gap(p.z, z));
                    if gy * gy + gz * gz >= r2 {
                        continue;
                    }
                }
                let mut m = a;
                #[cfg(target_arch = "x86_64")]
                while m + 4 <= b {
                    let [sx, sy, sz] = &self.coords;
                    // SAFETY: SSE2 is part of the x86-64 baseline.
                    let mut hits = unsafe { within4(sx, sy, sz, m, p, r2) };
                    while hits != 0 {
                        let c = m + hits.trailing_zeros() as usize;
                        if c != k {
                            list.push(item(c));
                        }
                        hits &= hits - 1;
                    }
                    m += 4;
                }
                for m in m..b {
                    if m != k && (sorted_pos[m] - p).length_squared() < r2 {
                        list.push(item(m));
                    }
                }
            }
            f(k, &list[before..]);
        }
    }
}

/// Bit `l` set where candidate `m + l` (of four, coordinates in `x`, `y`, `z`) is closer to `p`
/// than `sqrt(r2)`: the same `(x^2 + y^2) + z^2` as glam's `length_squared`, in SSE lanes, so
/// the same lists as one candidate at a time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn within4(x: &[f32], y: &[f32], z: &[f32], m: usize, p: Vec3, r2: f32) -> u32 {
    use std::arch::x86_64::*;
    let load = |v: &[f32]| _mm_set_ps(v[m + 3], v[m + 2], v[m + 1], v[m]);
    let dx = _mm_sub_ps(load(x), _mm_set1_ps(p.x));
    let dy = _mm_sub_ps(load(y), _mm_set1_ps(p.y));
    let dz = _mm_sub_ps(load(z), _mm_set1_ps(p.z));
    let d2 = _mm_add_ps(
        _mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy)),
        _mm_mul_ps(dz, dz),
    );
    _mm_movemask_ps(_mm_cmplt_ps(d2, _mm_set1_ps(r2))) as u32
}

/// Splits a flat per-pair array into one disjoint slice per particle (`offsets` as in
/// [`Neighbors::offsets`]), so that particles can fill their own pairs in parallel.
pub fn split_mut<'a, T>(data: &'a mut [T], offsets: &[u32]) -> Vec<&'a mut [T]> {
    let mut slices = Vec::with_capacity(offsets.len().saturating_sub(1));
    let mut rest = data;
    for w in offsets.windows(2) {
        let (head, tail) = rest.split_at_mut((w[1] - w[0]) as usize);
        slices.push(head);
        rest = tail;
    }
    slices
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_exactly_the_pairs_within_radius() {
        let mut pts = Vec::new();
        let mut s = 12345u64;
        for _ in 0..600 {
            let mut r = || {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 33) as f32 / (1u64 << 31) as f32) * 0.1 - 0.05
            };
            pts.push(Vec3::new(r(), r(), r()));
        }
        let n = Neighbors::build(&pts, 0.012);
        for i in 0..pts.len() {
            let mut want: Vec<u32> = (0..pts.len() as u32)
                .filter(|&j| j as usize != i && (pts[j as usize] - pts[i]).length() < 0.012)
                .collect();
            let mut got = n.of(i).to_vec();
            want.sort();
            got.sort();
            assert_eq!(got, want, "particle {i}");
        }
    }

    #[test]
    fn map_neighborhoods_hands_each_particle_the_neighbours_build_finds() {
        let mut s = 99u64;
        let pts: Vec<Vec3> = (0..500)
            .map(|_| {
                let mut r = || {
                    s = s
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    ((s >> 33) as f32 / (1u64 << 31) as f32) * 0.08
                };
                Vec3::new(r(), r(), r())
            })
            .collect();
        let key = |v: &Vec3| v.to_array().map(f32::to_bits);
        let n = Neighbors::build(&pts, 0.015);
        let got = Neighbors::map_neighborhoods(&pts, 0.015, |i, l| (i, l.to_vec()));
        assert_eq!(got.len(), pts.len());
        for (i, (j, l)) in got.iter().enumerate() {
            assert_eq!(*j, i);
            let mut have: Vec<_> = l.iter().map(key).collect();
            let mut want: Vec<_> = n.of(i).iter().map(|&j| key(&pts[j as usize])).collect();
            have.sort();
            want.sort();
            assert_eq!(have, want, "particle {i}");
        }
        // In a fixed order: the same neighbourhoods again.
        let again = Neighbors::map_neighborhoods(&pts, 0.015, |i, l| (i, l.to_vec()));
        assert_eq!(again, got);
    }
}
