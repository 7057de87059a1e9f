//! Surface tension as a continuum surface force (Brackbill, Kothe & Zemach 1992) whose
//! curvature comes from a smoothed colour field on a sparse grid.
//!
//! The Laplace pressure jump `sigma kappa` across the free surface is spread over the surface's
//! transition band as the body force `f = sigma kappa grad c` (N/m^3), `c` the liquid's colour
//! (1 inside, 0 outside), so that it integrates across the band to `sigma kappa` per unit area
//! whatever the band's width. The particles sample only the liquid side of the band, so the
//! force is divided by `D`, the share of the band's `int |grad c| dn = 1` that the layers of a
//! flat rest lattice sample (`sum_k s |grad c(z_k)|`, measured once per resolution on a slab
//! of the lattice, about 1/2); then a column of particles carries `sigma kappa` per area. So
//! `sigma` enters as itself: there is no coefficient to calibrate.
//!
//! Why a grid: the curvature is a second derivative of the surface, and a surface sampled by a
//! few particles per kernel gives it with a noise as large as its value (measured: a 10-90 %
//! range of 27-245 /m on a drop whose curvature is 100 /m), and that noise heated the drop
//! apart. Here the particles' volumes are splatted on a grid of the particle spacing (quadratic
//! B-spline weights, which sum to 1, so the inside reads 1), smoothed by a Gaussian of
//! [`SMOOTHING`] spacings, and the level sets' mean curvature
//! `kappa = -div(grad c / |grad c|)` is taken by central differences. Without the Gaussian the
//! drop of `liquids validate droplet` shed 151 particles and did not oscillate; with it the
//! period is 3.0 % off Rayleigh's at the default preset (fine 2.1 %, quick 13.7 %: there the
//! drop is 5 spacings in radius). Each particle takes the curvature at its
//! closest point on the `c = 1/2` level set (one Newton step along the normal), not on the
//! level set through itself: inside a curved surface the level sets are more curved (a
//! sphere's at depth `d` has `2 / (R - d)`).
//!
//! The grid holds only blocks of 8^3 nodes within a block of a particle, world-anchored, so a
//! pour that spans a table costs what its liquid's neighbourhood does. Every sum runs in a
//! fixed order (blocks sorted by key, particles in index order): the same bytes for any thread
//! count.
//!
//! Units: metres, seconds; `sigma` N/m, `rho` kg/m^3, accelerations m/s^2.

use glam::{IVec3, Vec3};
use rayon::prelude::*;

/// The colour level set that is the surface.
const ISO: f32 = 0.5;

/// Standard deviation of the Gaussian smoothing of the colour field, in particle spacings.
pub const SMOOTHING: f32 = 1.0;

/// Nodes around a particle where the smoothed field is read (the probe's 4^3 nodes after a
/// Newton step of up to 2 cells) and so where it can be non-zero (the splat's 1 node and the
/// Gaussian's 3).
const HALO: i32 = 4;

/// Nodes per block edge.
const B: i32 = 8;
const B3: usize = (B * B * B) as usize;
const NONE: u32 = u32::MAX;

/// The continuum surface force for one resolution.
#[derive(Clone, Debug)]
pub struct Csf {
    /// `sigma / rho` (m^3/s^2).
    sigma_over_rho: f32,
    /// Grid cell (m): the particle spacing.
    cell: f32,
    /// Gaussian weights of the smoothing, from the centre out.
    blur: Vec<f32>,
    /// `D`: the band share a flat lattice's particles sample (dimensionless).
    band: f32,
}

/// The smoothed colour on the blocks around the particles.
struct Field {
    /// Block coordinates, sorted by [`pack`].
    keys: Vec<IVec3>,
    /// For each block, its 27 neighbours' indices (`NONE` where absent), `(dz, dy, dx)` order.
    nbr: Vec<[u32; 27]>,
    /// Node values per block, x fastest.
    data: Vec<[f32; B3]>,
}

impl Field {
    fn block_of(&self, n: IVec3) -> Option<usize> {
        let k = pack(n.div_euclid(IVec3::splat(B)));
        self.keys.binary_search_by_key(&k, |q| pack(*q)).ok()
    }
}

/// Block coordinates as one sortable key (z, then y, then x).
fn pack(k: IVec3) -> u64 {
    let o = |c: i32| (c + (1 << 20)) as u64 & ((1 << 21) - 1);
    (o(k.z) << 42) | (o(k.y) << 21) | o(k.x)
}

fn unpack(k: u64) -> IVec3 {
    let c = |s: u32| ((k >> s) & ((1 << 21) - 1)) as i32 - (1 << 20);
    IVec3::new(c(0), c(21), c(42))
}

/// The neighbour offset of slot `m` of a block's 27 (`(dz, dy, dx)` order).
fn offset(m: usize) -> IVec3 {
    let m = m as i32;
    IVec3::new(m % 3 - 1, (m / 3) % 3 - 1, m / 9 - 1)
}

/// Quadratic B-spline weights of offsets -1, 0, 1 from the nearest node, and that node.
#[inline]
fn bspline(l: f32) -> (i32, [f32; 3]) {
    let n = l.round();
    let t = l - n;
    (
        n as i32,
        [
            0.5 * (0.5 - t) * (0.5 - t),
            0.75 - t * t,
            0.5 * (0.5 + t) * (0.5 + t),
        ],
    )
}

impl Csf {
    /// The force for surface tension `sigma` (N/m), rest density `rho0` (kg/m^3) and particle
    /// `spacing` (m).
    pub fn new(sigma: f64, rho0: f64, spacing: f32) -> Csf {
        let r = (3.0 * SMOOTHING).ceil() as usize;
        let mut w: Vec<f32> = (0..=r)
            .map(|k| (-0.5 * (k as f32 / SMOOTHING).powi(2)).exp())
            .collect();
        let sum: f32 = w[0] + 2.0 * w[1..].iter().sum::<f32>();
        w.iter_mut().for_each(|x| *x /= sum);
        let mut csf = Csf {
            sigma_over_rho: (sigma / rho0) as f32,
            cell: spacing,
            blur: w,
            band: 1.0,
        };
        csf.band = csf.flat_band();
        csf
    }

    /// `D`, measured on a slab of rest lattice: `sum_k s |grad c|` down the middle column's
    /// upper half (the slab's bottom is a surface too).
    fn flat_band(&self) -> f32 {
        let s = self.cell;
        let half = 12;
        let depth = 16;
        let mut x = Vec::new();
        for k in 0..depth {
            for j in -half..=half {
                for i in -half..=half {
                    // Off the nodes, as particles generally are.
                    x.push(Vec3::new(i as f32 + 0.31, j as f32 + 0.17, -(k as f32) - 0.5) * s);
                }
            }
        }
        let field = self.field(&x);
        let mut d = 0.0f64;
        for k in 0..depth / 2 {
            let p = Vec3::new(0.31, 0.17, -(k as f32) - 0.5) * s;
            if let Some(probe) = self.probe(&field, p) {
                d += (s * probe.1.length()) as f64;
            }
        }
        d as f32
    }

    /// The share `D` of the colour band that a flat lattice's particles sample.
    pub fn band(&self) -> f32 {
        self.band
    }

    /// The smoothed colour field of particles `x`.
    fn field(&self, x: &[Vec3]) -> Field {
        let inv = 1.0 / self.cell;
        let splat: Vec<(IVec3, [[f32; 3]; 3])> = x
            .par_iter()
            .map(|p| {
                let l = *p * inv;
                let (i, wx) = bspline(l.x);
                let (j, wy) = bspline(l.y);
                let (k, wz) = bspline(l.z);
                (IVec3::new(i, j, k), [wx, wy, wz])
            })
            .collect();
        let bb = IVec3::splat(B);
        // Blocks: those with a node within `HALO` of a particle (per axis), found from each
        // particle's own block and which of its faces the particle is near.
        let own: Vec<u64> = splat.iter().map(|(n, _)| pack(n.div_euclid(bb))).collect();
        let mut uniq = own.clone();
        uniq.par_sort_unstable();
        uniq.dedup();
        let own_id: Vec<u32> = own
            .par_iter()
            .map(|k| uniq.binary_search(k).unwrap_or(0) as u32)
            .collect();
        let mut masks = vec![0u32; uniq.len()];
        for ((n, _), &u) in splat.iter().zip(&own_id) {
            let l = n.rem_euclid(bb);
            let range = |c: i32| (-((c < HALO) as i32), (c + HALO >= B) as i32);
            let ((x0, x1), (y0, y1), (z0, z1)) = (range(l.x), range(l.y), range(l.z));
            let m = &mut masks[u as usize];
            for dz in z0..=z1 {
                for dy in y0..=y1 {
                    for dx in x0..=x1 {
                        *m |= 1 << ((dz + 1) * 9 + (dy + 1) * 3 + (dx + 1));
                    }
                }
            }
        }
        let mut all: Vec<u64> = Vec::with_capacity(uniq.len() * 8);
        for (k, m) in uniq.iter().zip(&masks) {
            let key = unpack(*k);
            for d in 0..27 {
                if m & (1 << d) != 0 {
                    all.push(pack(key + offset(d)));
                }
            }
        }
        all.par_sort_unstable();
        all.dedup();
        let keys: Vec<IVec3> = all.iter().map(|k| unpack(*k)).collect();
        let find = |k: IVec3| all.binary_search(&pack(k)).ok();
        let nbr: Vec<[u32; 27]> = keys
            .par_iter()
            .map(|k| {
                let mut t = [NONE; 27];
                for (m, slot) in t.iter_mut().enumerate() {
                    if let Some(id) = find(*k + offset(m)) {
                        *slot = id as u32;
                    }
                }
                t
            })
            .collect();
        // Particles binned by block, in index order within a block (every particle's own
        // block is active).
        let uniq_at: Vec<u32> = uniq
            .iter()
            .map(|k| all.binary_search(k).unwrap_or(0) as u32)
            .collect();
        let mut start = vec![0u32; keys.len() + 1];
        for &u in &own_id {
            start[uniq_at[u as usize] as usize + 1] += 1;
        }
        for b in 0..keys.len() {
            start[b + 1] += start[b];
        }
        let mut fill = start.clone();
        let mut order = vec![0u32; x.len()];
        for (p, &u) in own_id.iter().enumerate() {
            let b = uniq_at[u as usize] as usize;
            order[fill[b] as usize] = p as u32;
            fill[b] += 1;
        }
        // Splat by gathering: each block sums the particles of its neighbourhood.
        let data: Vec<[f32; B3]> = (0..keys.len())
            .into_par_iter()
            .map(|b| {
                let mut out = [0.0f32; B3];
                let base = keys[b] * B;
                for &nb in &nbr[b] {
                    if nb == NONE {
                        continue;
                    }
                    let nb = nb as usize;
                    for &p in &order[start[nb] as usize..start[nb + 1] as usize] {
                        let (n, w) = &splat[p as usize];
                        let rel = *n - base;
                        if rel.min_element() < -1 || rel.max_element() > B {
                            continue;
                        }
                        for (c, wz) in w[2].iter().enumerate() {
                            let z = rel.z + c as i32 - 1;
                            if !(0..B).contains(&z) {
                                continue;
                            }
                            for (bq, wy) in w[1].iter().enumerate() {
                                let y = rel.y + bq as i32 - 1;
                                if !(0..B).contains(&y) {
                                    continue;
                                }
                                let wzy = wz * wy;
                                for (a, wx) in w[0].iter().enumerate() {
                                    let xx = rel.x + a as i32 - 1;
                                    if (0..B).contains(&xx) {
                                        out[((z * B + y) * B + xx) as usize] += wzy * wx;
                                    }
                                }
                            }
                        }
                    }
                }
                out
            })
            .collect();
        let r = self.blur.len() - 1;
        let mut field = Field { keys, nbr, data };
        for axis in 0..3 {
            let f = &field;
            // Along `axis`, a node's line is its block's and the two neighbours' along it.
            let (lo_nb, hi_nb) = match axis {
                0 => (13 - 1, 13 + 1),
                1 => (13 - 3, 13 + 3),
                _ => (13 - 9, 13 + 9),
            };
            let stride = [1usize, B as usize, (B * B) as usize][axis];
            let smoothed: Vec<[f32; B3]> = (0..f.keys.len())
                .into_par_iter()
                .map(|b| {
                    let mut out = [0.0f32; B3];
                    let zero = [0.0f32; B3];
                    let get = |id: u32| {
                        if id == NONE {
                            &zero
                        } else {
                            &f.data[id as usize]
                        }
                    };
                    let (lo, mid, hi) = (get(f.nbr[b][lo_nb]), &f.data[b], get(f.nbr[b][hi_nb]));
                    let n = B as usize;
                    let mut line = [0.0f32; 3 * B as usize];
                    for base in 0..B3 {
                        // The first node of each line along `axis`.
                        if !(base / stride).is_multiple_of(n) {
                            continue;
                        }
                        for t in 0..n {
                            let id = base + t * stride;
                            line[t] = lo[id];
                            line[n + t] = mid[id];
                            line[2 * n + t] = hi[id];
                        }
                        for t in 0..n {
                            let c = n + t;
                            let mut acc = self.blur[0] * line[c];
                            for k in 1..=r {
                                acc += self.blur[k] * (line[c - k] + line[c + k]);
                            }
                            out[base + t * stride] = acc;
                        }
                    }
                    out
                })
                .collect();
            field.data = smoothed;
        }
        field
    }

    /// The colour and its gradient (1/m) at `p`, and the block it was read from.
    fn probe(&self, f: &Field, p: Vec3) -> Option<(f32, Vec3, usize)> {
        let l = p / self.cell;
        let n0 = l.floor().as_ivec3();
        let b = f.block_of(n0)?;
        let t = l - l.floor();
        let v = cube(f, b, n0);
        let inv = 1.0 / self.cell;
        let mut c = 0.0;
        let mut g = Vec3::ZERO;
        for (corner, w) in corners(t) {
            let (i, j, k) = (
                corner.x as usize + 1,
                corner.y as usize + 1,
                corner.z as usize + 1,
            );
            c += w * v[k][j][i];
            g += w
                * 0.5
                * inv
                * Vec3::new(
                    v[k][j][i + 1] - v[k][j][i - 1],
                    v[k][j + 1][i] - v[k][j - 1][i],
                    v[k + 1][j][i] - v[k - 1][j][i],
                );
        }
        Some((c, g, b))
    }

    /// The mean curvature (1/m) of the level set through `p`, from the 8 nodes around it.
    fn curvature(&self, f: &Field, b: usize, p: Vec3) -> f32 {
        let l = p / self.cell;
        let n0 = l.floor().as_ivec3();
        let t = l - l.floor();
        let v = cube(f, b, n0);
        let inv = 1.0 / self.cell;
        let inv2 = inv * inv;
        let mut kappa = 0.0;
        for (corner, w) in corners(t) {
            let (i, j, k) = (
                corner.x as usize + 1,
                corner.y as usize + 1,
                corner.z as usize + 1,
            );
            let c = v[k][j][i];
            let gx = 0.5 * (v[k][j][i + 1] - v[k][j][i - 1]) * inv;
            let gy = 0.5 * (v[k][j + 1][i] - v[k][j - 1][i]) * inv;
            let gz = 0.5 * (v[k + 1][j][i] - v[k - 1][j][i]) * inv;
            let gxx = (v[k][j][i + 1] - 2.0 * c + v[k][j][i - 1]) * inv2;
            let gyy = (v[k][j + 1][i] - 2.0 * c + v[k][j - 1][i]) * inv2;
            let gzz = (v[k + 1][j][i] - 2.0 * c + v[k - 1][j][i]) * inv2;
            let gxy = 0.25
                * (v[k][j + 1][i + 1] - v[k][j - 1][i + 1] - v[k][j + 1][i - 1]
                    + v[k][j - 1][i - 1])
                * inv2;
            let gxz = 0.25
                * (v[k + 1][j][i + 1] - v[k - 1][j][i + 1] - v[k + 1][j][i - 1]
                    + v[k - 1][j][i - 1])
                * inv2;
            let gyz = 0.25
                * (v[k + 1][j + 1][i] - v[k - 1][j + 1][i] - v[k + 1][j - 1][i]
                    + v[k - 1][j - 1][i])
                * inv2;
            let m2 = gx * gx + gy * gy + gz * gz;
            if m2 < (0.01 * inv).powi(2) {
                continue;
            }
            let num = gx * gx * (gyy + gzz) + gy * gy * (gxx + gzz) + gz * gz * (gxx + gyy)
                - 2.0 * (gx * gy * gxy + gx * gz * gxz + gy * gz * gyz);
            kappa += w * (-num / (m2 * m2.sqrt()));
        }
        kappa
    }

    /// The surface-tension acceleration (m/s^2) of every particle at `x`.
    pub fn accelerations(&self, x: &[Vec3]) -> Vec<Vec3> {
        if x.is_empty() {
            return Vec::new();
        }
        let field = self.field(x);
        let kmax = 1.0 / self.cell;
        let coef = self.sigma_over_rho / self.band;
        x.par_iter()
            .map(|&p| {
                let Some((c, g, b)) = self.probe(&field, p) else {
                    return Vec3::ZERO;
                };
                let m = g.length();
                if m < 1e-3 / self.cell {
                    return Vec3::ZERO;
                }
                // Closest point on the surface: a Newton step along the outward normal.
                let out = -g / m;
                let d = ((c - ISO) / m).clamp(-2.0 * self.cell, 2.0 * self.cell);
                let k = self.curvature(&field, b, p + out * d).clamp(-kmax, kmax);
                g * (coef * k)
            })
            .collect()
    }
}

/// The 4^3 node values around the cell whose lowest node is `n0`, as `[z][y][x]`, from
/// `n0 - 1` to `n0 + 2`.
fn cube(f: &Field, b: usize, n0: IVec3) -> [[[f32; 4]; 4]; 4] {
    // Per axis, the neighbour offset and local index of the four nodes.
    let rel = n0 - f.keys[b] * B;
    let split = |r: i32| -> [(usize, usize); 4] {
        std::array::from_fn(|t| {
            let q = r + t as i32 - 1;
            ((q.div_euclid(B) + 1) as usize, q.rem_euclid(B) as usize)
        })
    };
    let (sx, sy, sz) = (split(rel.x), split(rel.y), split(rel.z));
    let nbr = &f.nbr[b];
    let mut v = [[[0.0f32; 4]; 4]; 4];
    for (k, plane) in v.iter_mut().enumerate() {
        let (dz, lz) = sz[k];
        for (j, row) in plane.iter_mut().enumerate() {
            let (dy, ly) = sy[j];
            for (i, x) in row.iter_mut().enumerate() {
                let (dx, lx) = sx[i];
                let id = nbr[dz * 9 + dy * 3 + dx];
                if id != NONE {
                    *x = f.data[id as usize][(lz * B as usize + ly) * B as usize + lx];
                }
            }
        }
    }
    v
}

/// The 8 corners of a cell (0 or 1 per axis) and their trilinear weights at `t` in [0, 1)^3.
fn corners(t: Vec3) -> [(IVec3, f32); 8] {
    std::array::from_fn(|c| {
        let (a, b, e) = ((c & 1) as i32, ((c >> 1) & 1) as i32, ((c >> 2) & 1) as i32);
        let w = if a == 1 { t.x } else { 1.0 - t.x }
            * if b == 1 { t.y } else { 1.0 - t.y }
            * if e == 1 { t.z } else { 1.0 - t.z };
        (IVec3::new(a, b, e), w)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: f32 = 0.0024;
    const SIGMA: f64 = 0.0728;

    fn ball(radius: f32) -> Vec<Vec3> {
        let n = (radius / S).ceil() as i32 + 1;
        let mut x = Vec::new();
        for k in -n..=n {
            for j in -n..=n {
                for i in -n..=n {
                    let p = Vec3::new(i as f32, j as f32, k as f32) * S;
                    if p.length() <= radius {
                        x.push(p + Vec3::new(0.13, 0.29, 0.41) * S);
                    }
                }
            }
        }
        x
    }

    #[test]
    fn a_flat_lattice_samples_half_of_the_colour_band() {
        let b = Csf::new(SIGMA, 1000.0, S).band();
        assert!((b - 0.5).abs() < 0.01, "{b}");
    }

    #[test]
    fn a_sphere_is_pulled_in_by_its_laplace_pressure() {
        // The inward forces sum to the Laplace pressure 2 sigma / R over the area 4 pi R^2.
        let radius = 10.0 * S;
        let x = ball(radius);
        let centre = x.iter().copied().sum::<Vec3>() / x.len() as f32;
        // The particles' own equal-volume radius.
        let r = (3.0 * x.len() as f64 * (S as f64).powi(3) / (4.0 * std::f64::consts::PI)).cbrt();
        let csf = Csf::new(SIGMA, 1000.0, S);
        let a = csf.accelerations(&x);
        let m = 1000.0 * (S as f64).powi(3);
        let inward: f64 = x
            .iter()
            .zip(&a)
            .map(|(p, a)| -(a.dot((*p - centre).normalize()) as f64) * m)
            .sum();
        let laplace = 8.0 * std::f64::consts::PI * SIGMA * r;
        assert!(
            (inward / laplace - 1.0).abs() < 0.1,
            "{inward} N against {laplace} N"
        );
        // The inside feels nothing, and the net force is a small part of the total.
        let net: Vec3 = a.iter().copied().sum();
        assert!((net.length() as f64) * m < 0.02 * laplace, "{net}");
        let core = x
            .iter()
            .zip(&a)
            .filter(|(p, _)| (**p - centre).length() < 0.4 * radius);
        for (_, a) in core {
            assert!(a.length() < 1e-3, "{a}");
        }
    }

    #[test]
    fn a_flat_surface_feels_no_pull() {
        let mut x = Vec::new();
        for k in 0..10 {
            for j in -14..=14 {
                for i in -14..=14 {
                    x.push(Vec3::new(i as f32 + 0.2, j as f32 + 0.4, -(k as f32) - 0.5) * S);
                }
            }
        }
        let csf = Csf::new(SIGMA, 1000.0, S);
        let a = csf.accelerations(&x);
        // A drop of radius 10 spacings pulls its surface at sigma kappa |grad c| / (rho D),
        // about 2.5 m/s^2; the middle of a flat top, 6+ spacings from its edges, is flat.
        let sphere = (SIGMA * 2.0 / (10.0 * S as f64) / 1000.0 / 0.5 / (2.0 * S as f64)) as f32;
        for (p, a) in x.iter().zip(&a) {
            if p.x.abs() < 6.0 * S && p.y.abs() < 6.0 * S && p.z > -4.0 * S {
                assert!(a.length() < 0.05 * sphere, "{p} {a}");
            }
        }
    }

    #[test]
    fn the_force_is_the_same_for_any_thread_count() {
        let x = ball(7.0 * S);
        let csf = Csf::new(SIGMA, 1000.0, S);
        let run = |t: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| csf.accelerations(&x))
        };
        let (one, three) = (run(1), run(3));
        assert!(one
            .iter()
            .zip(&three)
            .all(|(a, b)| a.to_array() == b.to_array()));
        assert!(one.iter().any(|a| a.length() > 0.1));
    }
}
