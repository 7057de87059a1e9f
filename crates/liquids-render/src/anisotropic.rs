//! Anisotropic kernels for the liquid surface (Yu & Turk, "Reconstructing Surfaces of
//! Particle-Based Fluids Using Anisotropic Kernels", ACM TOG 2013).
//!
//! A round kernel turns a stream or a sheet one to three particles thick into a string of
//! beads: it cannot tell the direction along which the particles continue. Here each
//! particle's kernel is an ellipsoid fitted to its neighbourhood:
//!
//! 1. the weighted mean `x_w` and covariance `C` of the neighbours within twice the kernel
//!    support `h` (Yu & Turk's neighbourhood and weights `w = 1 - (d / 2h)^3`, the particle
//!    itself included), so that a kernel can reach across a gap wider than its round support;
//! 2. the eigenvalues `s1 >= s2 >= s3` of `C`, each raised to at least `s1 / max_stretch`
//!    (Yu & Turk's `k_r`), give the axis lengths `s_k`, normalised to a unit product, so every
//!    kernel keeps the round kernel's volume (and a particle among evenly spread neighbours
//!    keeps the round kernel); a particle with fewer than `min_neighbors` neighbours keeps the
//!    round kernel, its covariance being too uncertain;
//! 3. the kernel `W(d) = sigma / h^3 P(|G d|)` with `G = R diag(1 / s_k) R^T / h` (the cubic
//!    spline `P` of splashsurf, support 1), centred at the smoothed position
//!    `(1 - smoothing) x + smoothing x_h` (Yu & Turk's Laplacian step, their 0.9), `x_h` the
//!    weighted mean within the support alone: over twice it the step would pull the surface
//!    in by more than a spacing (a ball of particles lost 40 % of its volume);
//! 4. the field `phi(x) = sum_j V_j W_j(x - x_j)`, with `V_j` the particle's volume from its
//!    number density (as splashsurf), sampled on one lattice, filled and polygonised at `iso`
//!    by splashsurf's marching cubes cluster by cluster, each in the dense box of its kernels
//!    ([`reconstruct`]).
//!
//! Yu & Turk scale the axes by a constant `k_s` (1400, in their units) instead of to a unit
//! product; normalising the product keeps each particle's contribution to the field's
//! integral equal to its volume whatever the units, so the liquid's volume does not depend
//! on the particle size. Their `N_eps = 25` is meant for a full neighbourhood; a stream one
//! particle wide, particles 3 spacings apart, has 2 neighbours within `2h` (5 spacings), so
//! the default asks for 2 (the particle and two others fix a line through it).
//!
//! The grid is filled in slabs along its slowest axis in parallel; every grid point sums its
//! particles in index order, so the field (and the mesh) has the same bits for any number of
//! threads. Written here because splashsurf_lib reconstructs with round kernels only.

use glam::{Mat3, Vec3};
use liquids_sim::neighbors::Neighbors;
use rayon::prelude::*;
use splashsurf_lib::nalgebra::{Matrix3, Vector3};
use splashsurf_lib::{Aabb3d, DensityMap, UniformGrid};
use wide::f32x4;

use crate::{Error, Result};

/// Settings of the anisotropic kernels (dimensionless).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Anisotropy {
    /// Laplacian smoothing of the kernel centres toward the neighbours' mean, 0 to 1.
    pub smoothing: f32,
    /// Largest ratio of a kernel's longest to its shortest axis (>= 1).
    pub max_stretch: f32,
    /// Fewest neighbours for a stretched kernel.
    pub min_neighbors: usize,
}

/// The cubic spline of unit support, unnormalised: `P(q)`, `q = |d| / h`.
#[inline]
fn spline(q: f32) -> f32 {
    if q >= 1.0 {
        0.0
    } else if q > 0.5 {
        let t = 1.0 - q;
        2.0 * t * t * t
    } else {
        6.0 * (q * q * q - q * q) + 1.0
    }
}

/// The 3D normalisation of [`spline`] for support `h`: `8 / (pi h^3)`.
fn sigma(h: f32) -> f32 {
    8.0 / (std::f32::consts::PI * h * h * h)
}

/// One particle's kernel: centre, the matrix `G` (1/m) and the half-extent of its box (m).
struct Kernel {
    centre: Vec3,
    g: Mat3,
    half: Vec3,
    volume: f32,
}

/// The sums over one particle's neighbourhood that its kernel is made from.
struct Moments {
    /// `sum P(|d| / h)` over the support, the particle included (unnormalised density).
    density: f32,
    /// `sum w_h` and `sum w_h d` over the support, `w_h = 1 - (|d| / h)^3` (1 for the particle).
    sn: f32,
    near: Vec3,
    /// `sum w` and `sum w d` over twice the support, `w = 1 - (|d| / 2h)^3`.
    sw: f32,
    mean: Vec3,
    /// `sum w d d^T`: xx, yy, zz, xy, xz, yz.
    second: [f32; 6],
}

/// [`Moments`] of the particle at `x` whose neighbours within `reach` (`2h`) are `list`, in
/// one pass over the offsets `d = p - x` (the particle itself adds weight 1 at `d = 0`).
///
/// Four neighbours at a time in SIMD lanes, each lane summing its own quarter of the list and
/// the lanes added in a fixed order at the end: a pure function of the list, so the same bits
/// for any thread count. The scalar loop was a third of a frame's surface time (`perf` on
/// issue 14's pour, 270-500 neighbours a particle).
fn moments(x: Vec3, list: &[Vec3], h: f32, reach: f32) -> Moments {
    let zero = f32x4::splat(0.0);
    let one = f32x4::splat(1.0);
    let (hv, rv) = (f32x4::splat(h), f32x4::splat(reach));
    let (mut density, mut sn, mut sw) = (zero, zero, zero);
    let mut near = [zero; 3];
    let mut mean = [zero; 3];
    let mut second = [zero; 6];
    for chunk in list.chunks(4) {
        let (mut d, mut live) = ([[0f32; 4]; 3], [0f32; 4]);
        for (l, p) in chunk.iter().enumerate() {
            let o = *p - x;
            (d[0][l], d[1][l], d[2][l]) = (o.x, o.y, o.z);
            live[l] = 1.0;
        }
        let d = d.map(f32x4::from);
        let live = f32x4::from(live).simd_gt(zero);
        let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let q = dist / hv;
        // Within the support (the spline is zero beyond it).
        let inside = live & q.simd_lt(one);
        let t = one - q;
        let outer = f32x4::splat(2.0) * t * t * t;
        let inner = f32x4::splat(6.0) * (q * q * q - q * q) + one;
        density += inside & q.simd_gt(f32x4::splat(0.5)).bitselect(outer, inner);
        let w = inside & (one - q * q * q);
        sn += w;
        for a in 0..3 {
            near[a] += w * d[a];
        }
        let q = dist / rv;
        let w = live & (one - q * q * q);
        sw += w;
        let wd = [w * d[0], w * d[1], w * d[2]];
        for a in 0..3 {
            mean[a] += wd[a];
        }
        second[0] += wd[0] * d[0];
        second[1] += wd[1] * d[1];
        second[2] += wd[2] * d[2];
        second[3] += wd[0] * d[1];
        second[4] += wd[0] * d[2];
        second[5] += wd[1] * d[2];
    }
    let v = |a: [f32x4; 3]| Vec3::new(a[0].reduce_add(), a[1].reduce_add(), a[2].reduce_add());
    Moments {
        density: spline(0.0) + density.reduce_add(),
        sn: 1.0 + sn.reduce_add(),
        near: v(near),
        sw: 1.0 + sw.reduce_add(),
        mean: v(mean),
        second: second.map(f32x4::reduce_add),
    }
}

/// The kernels of `positions` for support `h` (m).
fn kernels(positions: &[Vec3], h: f32, a: &Anisotropy) -> Vec<Kernel> {
    let reach = 2.0 * h;
    let w0 = sigma(h);
    Neighbors::map_neighborhoods(positions, reach, |i, list| {
        let x = positions[i];
        // Number density (the particle included) -> volume, as splashsurf. The covariance
        // about the mean is `S / sw - m m^T`, `m` the mean offset: offsets are a few
        // spacings, so the subtraction loses nothing that matters in f32, and one pass
        // instead of a second over the 270 neighbours of a bulk particle was a third of the
        // kernels' time (measured with `perf` on a render).
        let Moments {
            density,
            sn,
            near,
            sw,
            mean,
            second: [sxx, syy, szz, sxy, sxz, syz],
        } = moments(x, list, h, reach);
        let density = w0 * density;
        let m = mean / sw;
        let centre = x + a.smoothing * (near / sn);
        let round = Mat3::IDENTITY / h;
        let (g, stretch) = if list.len() < a.min_neighbors {
            (round, Vec3::splat(1.0))
        } else {
            let inv = 1.0 / sw;
            let c = Matrix3::new(
                sxx * inv - m.x * m.x,
                sxy * inv - m.x * m.y,
                sxz * inv - m.x * m.z,
                sxy * inv - m.x * m.y,
                syy * inv - m.y * m.y,
                syz * inv - m.y * m.z,
                sxz * inv - m.x * m.z,
                syz * inv - m.y * m.z,
                szz * inv - m.z * m.z,
            );
            let e = c.symmetric_eigen();
            let top = e.eigenvalues.max();
            if top <= 0.0 || !top.is_finite() {
                (round, Vec3::splat(1.0))
            } else {
                let s = e.eigenvalues.map(|v| v.max(top / a.max_stretch));
                let norm = (s[0] * s[1] * s[2]).cbrt();
                let s = s / norm;
                let r = &e.eigenvectors;
                let col = |k: usize| Vec3::new(r[(0, k)], r[(1, k)], r[(2, k)]);
                let (r0, r1, r2) = (col(0), col(1), col(2));
                let rot = Mat3::from_cols(r0, r1, r2);
                let inv = Mat3::from_diagonal(Vec3::new(1.0 / s[0], 1.0 / s[1], 1.0 / s[2]));
                // Box half-extent along world axis a: h * |row a of R diag(s)|.
                let rs = rot * Mat3::from_diagonal(Vec3::new(s[0], s[1], s[2]));
                let ext = Vec3::new(rs.row(0).length(), rs.row(1).length(), rs.row(2).length());
                (rot * inv * rot.transpose() / h, ext)
            }
        };
        Kernel {
            centre,
            g,
            half: stretch * h,
            volume: 1.0 / density,
        }
    })
}

/// The surface mesh (splashsurf's) of `positions` with anisotropic kernels of support `h`
/// (m), sampled on a grid of `cell` (m), at the level `iso` of the volume-fraction field.
///
/// The grid is one lattice over all kernels, but it is filled and polygonised per
/// [`cluster`]: particles whose kernels cannot meet in one grid cube, each group in the box of
/// its own kernels. A splash spreads droplets over the table, and one dense box around them all
/// held 40 million points at frame 150 of issue 14's pour (its marching cubes took 200 ms, most
/// of the frame's mesh), nearly all of them empty. The field at each lattice point is the
/// same sum in the same order as over the whole box, and no cube sees two clusters, so the
/// triangles are those of the whole box, listed cluster by cluster (each cluster's vertices
/// placed from its own box's corner: the same within rounding).
pub fn reconstruct(
    positions: &[Vec3],
    h: f32,
    cell: f32,
    iso: f32,
    a: &Anisotropy,
) -> Result<splashsurf_lib::mesh::TriMesh3d<f32>> {
    let ks = kernels(positions, h, a);
    let lattice = Lattice::around(&ks, cell)?;
    let meshes = cluster(&ks, &lattice)
        .par_iter()
        .map(|c| c.triangulate(&ks, &lattice, sigma(h), iso))
        .collect::<Result<Vec<_>>>()?;
    let mut mesh = splashsurf_lib::mesh::TriMesh3d::<f32>::default();
    for m in meshes {
        let base = mesh.vertices.len();
        mesh.vertices.extend(m.vertices);
        mesh.triangles
            .extend(m.triangles.into_iter().map(|t| t.map(|i| i + base)));
    }
    Ok(mesh)
}

/// The field's grid: point `(i, j, k)` at `origin + (i, j, k) cell`.
struct Lattice {
    /// The first point (m).
    origin: Vec3,
    /// The points' spacing (m).
    cell: f32,
    /// Points per axis.
    points: [usize; 3],
}

impl Lattice {
    /// The lattice of spacing `cell` (m) around the kernels' boxes with two cells to spare,
    /// its first point on a multiple of `cell` (splashsurf's alignment, the same from frame to
    /// frame).
    fn around(ks: &[Kernel], cell: f32) -> Result<Lattice> {
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for k in ks {
            lo = lo.min(k.centre - k.half);
            hi = hi.max(k.centre + k.half);
        }
        let pad = Vec3::splat(2.0 * cell);
        let (lo, hi) = (lo - pad, hi + pad);
        let aabb = Aabb3d::new(
            Vector3::new(lo.x, lo.y, lo.z),
            Vector3::new(hi.x, hi.y, hi.z),
        );
        let grid = UniformGrid::<i64, f32>::from_aabb(&aabb, cell)
            .map_err(|e| Error::Surface(format!("surface grid: {e}")))?;
        let np = *grid.points_per_dim();
        let origin = grid.aabb().min();
        Ok(Lattice {
            origin: Vec3::new(origin.x, origin.y, origin.z),
            cell,
            points: [np[0] as usize, np[1] as usize, np[2] as usize],
        })
    }

    /// Point index range `[a, b)` along axis `d` where the kernel can be non-zero.
    fn range(&self, k: &Kernel, d: usize) -> (usize, usize) {
        let n = self.points[d];
        let a = ((k.centre[d] - k.half[d] - self.origin[d]) / self.cell)
            .ceil()
            .max(0.0) as usize;
        let b = (((k.centre[d] + k.half[d] - self.origin[d]) / self.cell).floor() as i64 + 1)
            .clamp(0, n as i64);
        (a.min(n), b as usize)
    }
}

/// Particles whose kernels may meet in a cube of the grid, and the box of lattice points
/// `[lo, hi)` that holds their non-zero field with two empty points around it.
#[derive(Debug, PartialEq)]
struct Cluster {
    /// Kernel indices, ascending.
    members: Vec<u32>,
    lo: [usize; 3],
    hi: [usize; 3],
}

/// Lattice points per side of the blocks the clustering links kernels through.
const BLOCK: usize = 16;

/// Groups the kernels so that no grid cube has non-zero corners from two groups: kernels
/// whose non-zero boxes, grown by one point each side, touch a common block of [`BLOCK`]^3
/// points are linked (so two kernels in different groups leave at least two empty points
/// between them along some axis), and groups are the linked components, ordered by their
/// first kernel. A pure function of the kernels: the same groups for any thread count.
fn cluster(ks: &[Kernel], lattice: &Lattice) -> Vec<Cluster> {
    let boxes: Vec<[(usize, usize); 3]> = ks
        .iter()
        .map(|k| [0, 1, 2].map(|d| lattice.range(k, d)))
        .collect();
    let blocks = lattice.points.map(|n| n.div_ceil(BLOCK) as u64);
    let mut touched: Vec<(u64, u32)> = Vec::new();
    for (i, b) in boxes.iter().enumerate() {
        if b.iter().any(|&(a, z)| a >= z) {
            continue;
        }
        let span = |d: usize| b[d].0.saturating_sub(1) / BLOCK..=b[d].1 / BLOCK;
        for x in span(0) {
            for y in span(1) {
                for z in span(2) {
                    let key = (x as u64 * blocks[1] + y as u64) * blocks[2] + z as u64;
                    touched.push((key, i as u32));
                }
            }
        }
    }
    touched.sort_unstable();
    let mut parent: Vec<u32> = (0..ks.len() as u32).collect();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let p = parent[parent[i as usize] as usize];
            parent[i as usize] = p;
            i = p;
        }
        i
    }
    for run in touched.chunk_by(|a, b| a.0 == b.0) {
        let mut first = root(&mut parent, run[0].1);
        for &(_, i) in &run[1..] {
            let r = root(&mut parent, i);
            // The smaller index becomes the root, so a group's root is its first kernel.
            let (lo, hi) = (first.min(r), first.max(r));
            parent[hi as usize] = lo;
            first = lo;
        }
    }
    let mut slot: Vec<u32> = vec![u32::MAX; ks.len()];
    let mut out: Vec<Cluster> = Vec::new();
    for (i, b) in boxes.iter().enumerate() {
        if b.iter().any(|&(a, z)| a >= z) {
            continue;
        }
        let r = root(&mut parent, i as u32) as usize;
        if slot[r] == u32::MAX {
            slot[r] = out.len() as u32;
            out.push(Cluster {
                members: Vec::new(),
                lo: [usize::MAX; 3],
                hi: [0; 3],
            });
        }
        let c = &mut out[slot[r] as usize];
        c.members.push(i as u32);
        for (d, &(a, z)) in b.iter().enumerate() {
            c.lo[d] = c.lo[d].min(a);
            c.hi[d] = c.hi[d].max(z);
        }
    }
    for c in &mut out {
        for d in 0..3 {
            c.lo[d] = c.lo[d].saturating_sub(2);
            c.hi[d] = (c.hi[d] + 2).min(lattice.points[d]);
        }
    }
    out
}

/// Adds `scale P(|v_t|)` to `row[t]`, `v_t` stepped from `v` by `b` (`v_{t+1} = v_t + b`), where
/// `|v_t| < 1`.
///
/// Four points at a time in SIMD lanes: the steps are still taken one by one, so each `v_t`
/// and each point's value are the bits of the plain loop (tested against it); the lanes do
/// the norm, the square root, the spline and the add. The plain loop was the largest part of
/// a frame's surface time (`perf` on issue 14's pour).
#[inline]
fn add_row(row: &mut [f32], mut v: Vec3, b: Vec3, scale: f32) {
    let one = f32x4::splat(1.0);
    let (two, six, half) = (f32x4::splat(2.0), f32x4::splat(6.0), f32x4::splat(0.5));
    let scale4 = f32x4::splat(scale);
    let mut packs = row.chunks_exact_mut(4);
    for pack in &mut packs {
        let mut q2 = [0f32; 4];
        for q in &mut q2 {
            *q = v.length_squared();
            v += b;
        }
        let q2 = f32x4::from(q2);
        let inside = q2.simd_lt(one);
        if !inside.any() {
            continue;
        }
        let q = q2.sqrt();
        let t = one - q;
        // The spline of [`spline`], its operations in the same order.
        let p = q
            .simd_gt(half)
            .bitselect(two * t * t * t, six * (q * q * q - q * q) + one);
        let old = f32x4::from(<[f32; 4]>::try_from(&*pack).unwrap_or_default());
        let new = inside.bitselect(old + scale4 * p, old);
        pack.copy_from_slice(&new.to_array());
    }
    for value in packs.into_remainder() {
        let q2 = v.length_squared();
        if q2 < 1.0 {
            *value += scale * spline(q2.sqrt());
        }
        v += b;
    }
}

impl Cluster {
    /// Fills the cluster's box with its kernels' field and polygonises it at `iso`; `w0` is
    /// the kernels' normalisation [`sigma`].
    fn triangulate(
        &self,
        ks: &[Kernel],
        lattice: &Lattice,
        w0: f32,
        iso: f32,
    ) -> Result<splashsurf_lib::mesh::TriMesh3d<f32>> {
        let (lo, hi) = (self.lo, self.hi);
        let (nx, ny, nz) = (hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
        let (origin, cell) = (lattice.origin, lattice.cell);
        // Slabs of SLAB x-layers; each slab's particles in index order.
        const SLAB: usize = 4;
        let slabs = nx.div_ceil(SLAB);
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); slabs];
        for &i in &self.members {
            let (a, b) = lattice.range(&ks[i as usize], 0);
            let (a, b) = (a.max(lo[0]) - lo[0], b.min(hi[0]) - lo[0]);
            if a < b {
                for m in members.iter_mut().take((b - 1) / SLAB + 1).skip(a / SLAB) {
                    m.push(i);
                }
            }
        }
        let layer = ny * nz;
        let mut field = vec![0f32; nx * layer];
        field
            .par_chunks_mut(SLAB * layer)
            .zip(members.par_iter())
            .enumerate()
            .for_each(|(s, (chunk, list))| {
                // Global lattice indices, so each point is computed as over the whole grid.
                let x0 = lo[0] + s * SLAB;
                let x1 = (x0 + SLAB).min(hi[0]);
                for &i in list {
                    let k = &ks[i as usize];
                    let (ax, bx) = lattice.range(k, 0);
                    let (ay, by) = lattice.range(k, 1);
                    let (az, bz) = lattice.range(k, 2);
                    let scale = w0 * k.volume;
                    // Along a z row the kernel's argument `G (p - c)` is `a + t b`, `t` the
                    // points from the one nearest the centre: only the points where
                    // `|a + t b| < 1` can add to the field, so each row runs over its roots (a
                    // point wider each side for round-off), stepping `a + t b` by `b`, and rows
                    // that miss the ellipsoid are skipped: the box's corners, half its points,
                    // are not visited, and a point costs an add instead of a matrix product.
                    let zc = ((k.centre.z - origin.z) / cell).round();
                    let b = k.g * Vec3::new(0.0, 0.0, cell);
                    let bb = b.length_squared();
                    for xi in ax.max(x0)..bx.min(x1) {
                        for yi in ay..by {
                            let base = (xi - x0) * layer + (yi - lo[1]) * nz;
                            let row = origin + Vec3::new(xi as f32, yi as f32, zc) * cell;
                            let a = k.g * (row - k.centre);
                            let (ab, aa) = (a.dot(b), a.length_squared());
                            // `aa - ab^2 / bb` is the least `|a + t b|^2` along the row.
                            if aa - ab * ab / bb > 1.001 {
                                continue;
                            }
                            let root = ((ab * ab - bb * (aa - 1.0)).max(0.0)).sqrt();
                            let t0 = ((-ab - root) / bb).floor() - 1.0 + zc;
                            let t1 = ((-ab + root) / bb).ceil() + 2.0 + zc;
                            let za = (t0.max(0.0) as usize).max(az);
                            let zb = (t1.max(0.0) as usize).min(bz);
                            let v = a + b * (za as f32 - zc);
                            let row = &mut chunk[base + za - lo[2]..base + za.max(zb) - lo[2]];
                            add_row(row, v, b, scale);
                        }
                    }
                }
            });
        let corner = origin + Vec3::new(lo[0] as f32, lo[1] as f32, lo[2] as f32) * cell;
        let grid = UniformGrid::<i64, f32>::new(
            &Vector3::new(corner.x, corner.y, corner.z),
            &[nx as i64 - 1, ny as i64 - 1, nz as i64 - 1],
            cell,
        )
        .map_err(|e| Error::Surface(format!("surface grid: {e}")))?;
        lift_off_iso(&mut field, iso);
        let map: DensityMap<i64, f32> = field.into();
        splashsurf_lib::marching_cubes::triangulate_density_map(&grid, &map, iso)
            .map_err(|e| Error::Surface(format!("marching cubes: {e}")))
    }
}

/// Moves every value of `field` that is exactly `iso` to the next float above it.
/// splashsurf's marching cubes (0.14) makes the edge vertices of a point that is not below
/// `iso` (`v < iso` is false), but marks a cell corner as inside only when `v > iso`: a point
/// exactly at `iso` gets edge vertices and an outside corner, its cell's case asks for a
/// vertex that was never made, and the triangulation fails ("missing iso surface vertex").
/// It happened at frame 147 of the standard dataset's `mug-fruit-bowl-60-partial` (one point
/// of 1.06 million at exactly 0.6). The next float up is inside for both tests and moves the
/// surface by less than a float's rounding.
fn lift_off_iso(field: &mut [f32], iso: f32) {
    for v in field.iter_mut().filter(|v| **v == iso) {
        *v = iso.next_up();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_point_exactly_at_the_iso_value_still_triangulates() {
        // 4^3 points, zero but for the cell from (1, 1, 1) to (2, 2, 2): its corner (1, 1, 1)
        // exactly at the iso value, the opposite corner outside (0), the other six inside
        // (1.0). The first corner's edges out of the cell cross the surface, its edges in
        // the cell do not, so splashsurf marks it inside only in the cells outside this one.
        let (n, iso) = (4usize, 0.6f32);
        let mut field = vec![0f32; n * n * n];
        let at = |x: usize, y: usize, z: usize| x * n * n + y * n + z;
        for x in 1..3 {
            for y in 1..3 {
                for z in 1..3 {
                    field[at(x, y, z)] = 1.0;
                }
            }
        }
        field[at(1, 1, 1)] = iso;
        field[at(2, 2, 2)] = 0.0;
        let grid = UniformGrid::<i64, f32>::new(&Vector3::zeros(), &[3, 3, 3], 0.1).unwrap();
        let triangulate = |f: Vec<f32>| {
            let map: DensityMap<i64, f32> = f.into();
            splashsurf_lib::marching_cubes::triangulate_density_map(&grid, &map, iso)
        };
        // As splashsurf is given it, the point is both inside and outside.
        assert!(triangulate(field.clone()).is_err());
        lift_off_iso(&mut field, iso);
        let mesh = triangulate(field).unwrap();
        assert!(!mesh.triangles.is_empty());
    }

    #[test]
    fn the_kernel_integrates_to_one_whatever_its_stretch() {
        let h = 1.0;
        let n = 60;
        let d = 2.0 * h / n as f32;
        let mut sum = 0.0f64;
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    let p = Vec3::new(i as f32, j as f32, k as f32) * d - Vec3::splat(h) + d / 2.0;
                    sum += (sigma(h) * spline(p.length() / h)) as f64;
                }
            }
        }
        let total = sum * (d as f64).powi(3);
        assert!((total - 1.0).abs() < 0.01, "{total}");
    }

    fn lcg(seed: u64) -> impl FnMut() -> f32 {
        let mut s = seed;
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        }
    }

    #[test]
    fn a_row_in_lanes_has_the_bits_of_the_plain_loop() {
        let mut r = lcg(3);
        for n in [0, 1, 3, 4, 5, 8, 13, 31] {
            for _ in 0..50 {
                let v = Vec3::new(r(), r(), r()) * 1.2;
                let b = Vec3::new(r(), r(), r()) * 0.3;
                let scale = 0.5 + r();
                let start: Vec<f32> = (0..n).map(|_| r().abs()).collect();
                let mut lanes = start.clone();
                add_row(&mut lanes, v, b, scale);
                let mut plain = start;
                let mut x = v;
                for value in &mut plain {
                    let q2 = x.length_squared();
                    if q2 < 1.0 {
                        *value += scale * spline(q2.sqrt());
                    }
                    x += b;
                }
                let bits = |a: &[f32]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&lanes), bits(&plain), "{n} points");
            }
        }
    }

    #[test]
    fn moments_in_lanes_agree_with_the_sums_taken_one_by_one() {
        let mut r = lcg(5);
        let h = 0.01;
        for n in [0, 1, 2, 5, 40, 271] {
            let x = Vec3::new(r(), r(), r()) * 0.1;
            let list: Vec<Vec3> = (0..n)
                .map(|_| loop {
                    let d = Vec3::new(r(), r(), r()) * 2.0 * h;
                    if d.length() < 2.0 * h {
                        break x + d;
                    }
                })
                .collect();
            let m = moments(x, &list, h, 2.0 * h);
            let (mut density, mut sn, mut sw) = (spline(0.0) as f64, 1.0f64, 1.0f64);
            let (mut near, mut mean) = ([0f64; 3], [0f64; 3]);
            let mut second = [0f64; 6];
            for p in &list {
                let d = (*p - x).as_dvec3();
                let dist = d.length();
                if dist < h as f64 {
                    let q = dist / h as f64;
                    density += spline(q as f32) as f64;
                    let w = 1.0 - q * q * q;
                    sn += w;
                    for a in 0..3 {
                        near[a] += w * d[a];
                    }
                }
                let q = dist / (2.0 * h as f64);
                let w = 1.0 - q * q * q;
                sw += w;
                for a in 0..3 {
                    mean[a] += w * d[a];
                }
                let pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];
                for (k, (i, j)) in pairs.into_iter().enumerate() {
                    second[k] += w * d[i] * d[j];
                }
            }
            let close = |got: f32, want: f64, scale: f64| {
                assert!(
                    (got as f64 - want).abs() <= 1e-5 * scale,
                    "{n}: {got} against {want}"
                );
            };
            close(m.density, density, density);
            close(m.sn, sn, sn);
            close(m.sw, sw, sw);
            for a in 0..3 {
                close(m.near[a], near[a], sn * h as f64);
                close(m.mean[a], mean[a], sw * h as f64);
            }
            for (&got, &want) in m.second.iter().zip(&second) {
                close(got, want, sw * (h * h) as f64);
            }
        }
    }

    #[test]
    fn clusters_give_the_surface_of_the_whole_box() {
        // Two balls of particles apart, a pair and a lone particle between them: four
        // clusters, whose triangles are those of one box around everything.
        let s = 0.004;
        let mut pts = Vec::new();
        for c in [Vec3::ZERO, Vec3::new(0.3, 0.0, 0.0)] {
            for i in -4i32..=4 {
                for j in -4i32..=4 {
                    for k in -4i32..=4 {
                        let d = Vec3::new(i as f32, j as f32, k as f32) * s;
                        if d.length() <= 4.0 * s {
                            pts.push(c + d);
                        }
                    }
                }
            }
        }
        pts.push(Vec3::new(0.15, 0.15, 0.0));
        pts.push(Vec3::new(0.15 + s, 0.15, 0.0));
        pts.push(Vec3::new(0.15, -0.15, 0.1));
        let a = Anisotropy {
            smoothing: 0.9,
            max_stretch: 4.0,
            min_neighbors: 2,
        };
        let r = s * (3.0 / (4.0 * std::f32::consts::PI)).cbrt();
        let (h, cell, iso) = (4.0 * r, r, 0.6);
        let split = reconstruct(&pts, h, cell, iso, &a).unwrap();
        // The same lattice, one cluster over all of it.
        let ks = kernels(&pts, h, &a);
        let lattice = Lattice::around(&ks, cell).unwrap();
        assert_eq!(cluster(&ks, &lattice).len(), 4);
        let whole = Cluster {
            members: (0..ks.len() as u32).collect(),
            lo: [0; 3],
            hi: lattice.points,
        }
        .triangulate(&ks, &lattice, sigma(h), iso)
        .unwrap();
        assert!(!whole.triangles.is_empty());
        assert_eq!(split.triangles.len(), whole.triangles.len());
        // Each vertex of one is a vertex of the other within rounding, and each triangle of
        // one is a triangle of the other.
        let key = |v: &Vector3<f32>| [v.x, v.y, v.z].map(|x| (x / 1e-4).floor() as i64);
        let mut cells: std::collections::HashMap<[i64; 3], Vec<usize>> = Default::default();
        for (i, v) in whole.vertices.iter().enumerate() {
            cells.entry(key(v)).or_default().push(i);
        }
        let same: Vec<usize> = split
            .vertices
            .iter()
            .map(|v| {
                let k = key(v);
                let mut near = (0..27).flat_map(|n| {
                    let c = [k[0] + n % 3 - 1, k[1] + n / 3 % 3 - 1, k[2] + n / 9 - 1];
                    cells.get(&c).into_iter().flatten().copied()
                });
                near.find(|&i| (whole.vertices[i] - v).amax() < 1e-6)
                    .unwrap_or_else(|| {
                        panic!("vertex {v:?} of the clusters not in the whole box's")
                    })
            })
            .collect();
        let sorted = |t: [usize; 3]| {
            let mut t = t;
            t.sort();
            t
        };
        let mut a: Vec<[usize; 3]> = split
            .triangles
            .iter()
            .map(|t| sorted(t.map(|i| same[i])))
            .collect();
        let mut b: Vec<[usize; 3]> = whole.triangles.iter().map(|&t| sorted(t)).collect();
        a.sort();
        b.sort();
        assert_eq!(a, b);
    }

    #[test]
    fn a_line_of_particles_gets_kernels_stretched_along_it() {
        let s = 0.004;
        let line: Vec<Vec3> = (0..20).map(|i| Vec3::new(i as f32 * s, 0.0, 0.0)).collect();
        let a = Anisotropy {
            smoothing: 0.0,
            max_stretch: 4.0,
            min_neighbors: 2,
        };
        let ks = kernels(&line, 2.5 * s, &a);
        let k = &ks[10];
        // |G d| is smaller along the line than across it: the kernel reaches farther along.
        let along = (k.g * Vec3::X).length();
        let across = (k.g * Vec3::Y).length();
        assert!(
            across / along > 3.9 && across / along < 4.1,
            "{along} {across}"
        );
        assert!(k.half.x > k.half.y * 3.9);
        // The product of the axes is 1: det G = 1 / h^3.
        let det = k.g.determinant() * (2.5 * s).powi(3);
        assert!((det - 1.0).abs() < 1e-3, "{det}");
    }
}
