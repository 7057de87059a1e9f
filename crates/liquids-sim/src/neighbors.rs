//! Fixed-radius neighbour search on a sorted uniform grid (cell size = kernel support).
//!
//! Particles are sorted by cell key (ties by index, so the order is unique); the cells of one
//! `(y, z)` row have consecutive keys, so the 27 neighbouring cells are 9 contiguous key ranges,
//! each found by binary search. Lists are stored flat (CSR). Every list is in a fixed order, so
//! sums over neighbours are bitwise reproducible whatever the thread count. On x86-64 the
//! candidates are tested four at a time (SSE): the search was 15 % of a default-preset pour's
//! time one candidate at a time (measured with `perf`).

use glam::Vec3;
use rayon::prelude::*;

const OFF: i64 = 1 << 20;
const SPAN: i64 = 1 << 21;

fn cell_of(p: Vec3, inv: f32) -> [i64; 3] {
    [
        ((p.x * inv).floor() as i64).clamp(-OFF + 1, OFF - 2),
        ((p.y * inv).floor() as i64).clamp(-OFF + 1, OFF - 2),
        ((p.z * inv).floor() as i64).clamp(-OFF + 1, OFF - 2),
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
        let inv = 1.0 / radius;
        let r2 = radius * radius;
        let cells_of: Vec<[i64; 3]> = positions.par_iter().map(|p| cell_of(*p, inv)).collect();
        let mut sorted: Vec<(i64, u32)> = cells_of
            .par_iter()
            .enumerate()
            .map(|(i, c)| (key(*c), i as u32))
            .collect();
        sorted.par_sort_unstable();
        // Runs of equal keys are the occupied cells: (key, first, end) into `sorted`.
        let mut cells: Vec<(i64, u32, u32)> = Vec::new();
        for (k, s) in sorted.iter().enumerate() {
            match cells.last_mut() {
                Some(c) if c.0 == s.0 => c.2 = k as u32 + 1,
                _ => cells.push((s.0, k as u32, k as u32 + 1)),
            }
        }
        let sorted_pos: Vec<Vec3> = sorted.par_iter().map(|s| positions[s.1 as usize]).collect();
        #[cfg(target_arch = "x86_64")]
        let (sx, sy, sz): (Vec<f32>, Vec<f32>, Vec<f32>) = (
            sorted_pos.par_iter().map(|p| p.x).collect(),
            sorted_pos.par_iter().map(|p| p.y).collect(),
            sorted_pos.par_iter().map(|p| p.z).collect(),
        );
        // Per occupied cell: the lists of its particles, found among the 9 contiguous runs of
        // the 27 surrounding cells.
        let per_cell: Vec<(Vec<u32>, Vec<u32>)> = cells
            .par_iter()
            .map(|&(_, first, end)| {
                let c = cells_of[sorted[first as usize].1 as usize];
                let mut ranges = [(0usize, 0usize); 9];
                for (r, (dy, dz)) in ranges
                    .iter_mut()
                    .zip((-1..=1).flat_map(|dz| (-1..=1).map(move |dy| (dy, dz))))
                {
                    let lo = key([c[0] - 1, c[1] + dy, c[2] + dz]);
                    let hi = key([c[0] + 1, c[1] + dy, c[2] + dz]);
                    let a = cells.partition_point(|x| x.0 < lo);
                    let b = a + cells[a..].partition_point(|x| x.0 <= hi);
                    if a < b {
                        *r = (cells[a].1 as usize, cells[b - 1].2 as usize);
                    }
                }
                let mut counts = Vec::with_capacity((end - first) as usize);
                let mut list = Vec::new();
                for k in first as usize..end as usize {
                    let p = sorted_pos[k];
                    let before = list.len();
                    for &(a, b) in &ranges {
                        let mut m = a;
                        #[cfg(target_arch = "x86_64")]
                        while m + 4 <= b {
                            // SAFETY: SSE2 is part of the x86-64 baseline.
                            let mut hits = unsafe { within4(&sx, &sy, &sz, m, p, r2) };
                            while hits != 0 {
                                let c = m + hits.trailing_zeros() as usize;
                                if c != k {
                                    list.push(sorted[c].1);
                                }
                                hits &= hits - 1;
                            }
                            m += 4;
                        }
                        for m in m..b {
                            if m != k && (sorted_pos[m] - p).length_squared() < r2 {
                                list.push(sorted[m].1);
                            }
                        }
                    }
                    counts.push((list.len() - before) as u32);
                }
                (counts, list)
            })
            .collect();
        // Scatter into particle order: each particle's list (the cells' lists run in sorted
        // order) copied into its own slice, in parallel (this was an eighth of the solver's
        // serial time).
        let n = positions.len();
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
}
