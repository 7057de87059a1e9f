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
//!    number density (as splashsurf), sampled on a dense grid and polygonised at `iso` by
//!    splashsurf's marching cubes.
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

/// The kernels of `positions` for support `h` (m).
fn kernels(positions: &[Vec3], h: f32, a: &Anisotropy) -> Vec<Kernel> {
    let reach = 2.0 * h;
    let w0 = sigma(h);
    Neighbors::map_neighborhoods(positions, reach, |i, list| {
        let x = positions[i];
        // Number density (the particle included) -> volume, as splashsurf.
        // The weighted means over the support (for the smoothed centre) and over twice it
        // (for the covariance), and the covariance's second moments, in one pass over the
        // offsets `d = p - x` (the particle itself adds weight 1 at d = 0): the covariance
        // about the mean is `S / sw - m m^T`, `m` the mean offset. Offsets are a few
        // spacings, so the subtraction loses nothing that matters in f32; one pass instead
        // of a second over the 270 neighbours of a bulk particle was a third of the kernels'
        // time (measured with `perf` on a render).
        let mut density = w0 * spline(0.0);
        let (mut sn, mut near) = (1.0f32, Vec3::ZERO);
        let (mut sw, mut mean) = (1.0f32, Vec3::ZERO);
        let (mut sxx, mut syy, mut szz) = (0.0f32, 0.0f32, 0.0f32);
        let (mut sxy, mut sxz, mut syz) = (0.0f32, 0.0f32, 0.0f32);
        for &p in list {
            let d = p - x;
            let dist = d.length();
            if dist < h {
                // (The spline is zero beyond the support.)
                let q = dist / h;
                density += w0 * spline(q);
                let w = 1.0 - q * q * q;
                sn += w;
                near += w * d;
            }
            let q = dist / reach;
            let w = 1.0 - q * q * q;
            let wd = w * d;
            sw += w;
            mean += wd;
            sxx += wd.x * d.x;
            syy += wd.y * d.y;
            szz += wd.z * d.z;
            sxy += wd.x * d.y;
            sxz += wd.x * d.z;
            syz += wd.y * d.z;
        }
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
pub fn reconstruct(
    positions: &[Vec3],
    h: f32,
    cell: f32,
    iso: f32,
    a: &Anisotropy,
) -> Result<splashsurf_lib::mesh::TriMesh3d<f32>> {
    let ks = kernels(positions, h, a);
    let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
    for k in &ks {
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
    let (nx, ny, nz) = (np[0] as usize, np[1] as usize, np[2] as usize);
    let origin = grid.aabb().min();
    let origin = Vec3::new(origin.x, origin.y, origin.z);
    let w0 = sigma(h);
    // Point index range [lo, hi) of a kernel along axis `d`.
    let range = |k: &Kernel, d: usize, n: usize| {
        let a = ((k.centre[d] - k.half[d] - origin[d]) / cell)
            .ceil()
            .max(0.0) as usize;
        let b =
            (((k.centre[d] + k.half[d] - origin[d]) / cell).floor() as i64 + 1).clamp(0, n as i64);
        (a.min(n), b as usize)
    };
    // Slabs of SLAB x-layers; each slab's particles in index order.
    const SLAB: usize = 4;
    let slabs = nx.div_ceil(SLAB);
    let mut members: Vec<Vec<u32>> = vec![Vec::new(); slabs];
    for (i, k) in ks.iter().enumerate() {
        let (a, b) = range(k, 0, nx);
        if a < b {
            for m in members.iter_mut().take((b - 1) / SLAB + 1).skip(a / SLAB) {
                m.push(i as u32);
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
            let x0 = s * SLAB;
            let x1 = (x0 + SLAB).min(nx);
            for &i in list {
                let k = &ks[i as usize];
                let (ax, bx) = range(k, 0, nx);
                let (ay, by) = range(k, 1, ny);
                let (az, bz) = range(k, 2, nz);
                let scale = w0 * k.volume;
                // Along a z row the kernel's argument `G (p - c)` is `a + t b`, `t` the points
                // from the one nearest the centre: only the points where `|a + t b| < 1` can
                // add to the field, so each row runs over its roots (a point wider each side
                // for round-off), stepping `a + t b` by `b`, and rows that miss the ellipsoid
                // are skipped: the box's corners, half its points, are not visited, and a
                // point costs an add instead of a matrix product.
                let zc = ((k.centre.z - origin.z) / cell).round();
                let b = k.g * Vec3::new(0.0, 0.0, cell);
                let bb = b.length_squared();
                for xi in ax.max(x0)..bx.min(x1) {
                    for yi in ay..by {
                        let base = (xi - x0) * layer + yi * nz;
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
                        let mut v = a + b * (za as f32 - zc);
                        for value in &mut chunk[base + za..base + za.max(zb)] {
                            let q2 = v.length_squared();
                            if q2 < 1.0 {
                                *value += scale * spline(q2.sqrt());
                            }
                            v += b;
                        }
                    }
                }
            }
        });
    let map: DensityMap<i64, f32> = field.into();
    splashsurf_lib::marching_cubes::triangulate_density_map(&grid, &map, iso)
        .map_err(|e| Error::Surface(format!("marching cubes: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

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
