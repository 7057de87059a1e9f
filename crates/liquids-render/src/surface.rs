//! The liquid's surface at one frame: an SPH volume-fraction field of the particles, with
//! anisotropic kernels (Yu & Turk 2013, [`crate::anisotropic`]; the default) or round ones
//! (splashsurf_lib's reconstruction), polygonised by marching cubes (splashsurf_lib), with
//! smooth area-weighted vertex normals.

use glam::Vec3;
use liquids_scene::TriMesh;
use serde::{Deserialize, Serialize};
use splashsurf_lib::nalgebra::Vector3;
use splashsurf_lib::{Parameters, SpatialDecomposition};

use crate::{Error, Result};

/// Surface reconstruction parameters, relative to the particle radius `r`, the radius of the
/// sphere of one particle's volume (`r = spacing * (3 / (4 pi))^(1/3) = 0.62 spacing`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurfaceConfig {
    /// Kernel compact support radius, in units of `r` (splashsurf's usual 4).
    pub support: f32,
    /// Marching-cubes cell size, in units of `r` (smaller: finer surface, more triangles).
    pub cube_size: f32,
    /// Iso-surface threshold as a fraction of the rest density.
    pub iso: f32,
    /// The kernels: `anisotropic` (stretched along streams and sheets, Yu & Turk 2013; the
    /// default) or `isotropic` (round, splashsurf's reconstruction). Measured against each
    /// other in BENCHMARKS.md.
    pub kernels: Kernels,
    /// Anisotropic: smoothing of the kernel centres toward their neighbours' weighted mean,
    /// 0 (none) to 1 (Yu & Turk use 0.9).
    pub smoothing: f32,
    /// Anisotropic: the largest ratio of a kernel's longest to shortest axis (Yu & Turk's 4).
    pub max_stretch: f32,
    /// Anisotropic: the fewest neighbours (within twice the support) for a stretched kernel;
    /// fewer keep the round one.
    pub min_neighbors: usize,
}

/// The kernels of the surface reconstruction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kernels {
    /// Stretched along each particle's neighbourhood (Yu & Turk 2013).
    Anisotropic,
    /// Round (splashsurf_lib's reconstruction).
    Isotropic,
}

impl Kernels {
    /// Both.
    pub const ALL: [Kernels; 2] = [Kernels::Anisotropic, Kernels::Isotropic];
}

liquids_scene::cli_names!(Kernels, "surface kernels", { Anisotropic => "anisotropic", Isotropic => "isotropic" });

impl Default for SurfaceConfig {
    fn default() -> Self {
        SurfaceConfig {
            support: 4.0,
            cube_size: 1.0,
            iso: 0.6,
            kernels: Kernels::Anisotropic,
            smoothing: 0.9,
            max_stretch: 4.0,
            min_neighbors: 2,
        }
    }
}

impl SurfaceConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        for (name, v, lo, hi) in [
            ("surface.support", self.support, 1.0, 20.0),
            ("surface.cube_size", self.cube_size, 0.1, 10.0),
            ("surface.iso", self.iso, 0.01, 2.0),
            ("surface.smoothing", self.smoothing, 0.0, 1.0),
            ("surface.max_stretch", self.max_stretch, 1.0, 100.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(Error::BadValue {
                    name,
                    value: v.to_string(),
                    why: format!("must be in [{lo}, {hi}]"),
                });
            }
        }
        Ok(())
    }
}

/// The closed surface around `positions` (world, m) of particles `spacing` apart at rest;
/// outward winding and normals. Empty when there are no particles. Single-threaded, so the
/// same particles always give the same mesh.
pub fn reconstruct(positions: &[Vec3], spacing: f32, cfg: &SurfaceConfig) -> Result<TriMesh> {
    if positions.is_empty() {
        return Ok(TriMesh::default());
    }
    let r = spacing * (3.0 / (4.0 * std::f32::consts::PI)).cbrt();
    if cfg.kernels == Kernels::Anisotropic {
        let a = crate::anisotropic::Anisotropy {
            smoothing: cfg.smoothing,
            max_stretch: cfg.max_stretch,
            min_neighbors: cfg.min_neighbors,
        };
        let mesh = crate::anisotropic::reconstruct(
            positions,
            cfg.support * r,
            cfg.cube_size * r,
            cfg.iso,
            &a,
        )?;
        return Ok(to_trimesh(&mesh));
    }
    let params = Parameters {
        particle_radius: r,
        rest_density: 1000.0,
        compact_support_radius: cfg.support * r,
        cube_size: cfg.cube_size * r,
        iso_surface_threshold: cfg.iso,
        particle_aabb: None,
        enable_multi_threading: false,
        enable_simd: true,
        spatial_decomposition: SpatialDecomposition::None,
        global_neighborhood_list: false,
    };
    let pts: Vec<Vector3<f32>> = positions
        .iter()
        .map(|p| Vector3::new(p.x, p.y, p.z))
        .collect();
    let rec = splashsurf_lib::reconstruct_surface::<i64, f32>(&pts, &params)
        .map_err(|e| Error::Surface(e.to_string()))?;
    Ok(to_trimesh(&rec.mesh))
}

fn to_trimesh(mesh: &splashsurf_lib::mesh::TriMesh3d<f32>) -> TriMesh {
    let normals = mesh.vertex_normals();
    TriMesh {
        positions: mesh
            .vertices
            .iter()
            .map(|v| Vec3::new(v.x, v.y, v.z))
            .collect(),
        normals: normals.iter().map(|n| Vec3::new(n.x, n.y, n.z)).collect(),
        triangles: mesh.triangles.iter().map(|t| t.map(|i| i as u32)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball(spacing: f32, radius: f32) -> Vec<Vec3> {
        let n = (radius / spacing).ceil() as i32;
        let mut v = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                for k in -n..=n {
                    let p = Vec3::new(i as f32, j as f32, k as f32) * spacing;
                    if p.length() <= radius {
                        v.push(p + Vec3::new(0.1, 0.0, 0.2));
                    }
                }
            }
        }
        v
    }

    #[test]
    fn a_ball_of_particles_gives_a_closed_ball_of_about_its_volume() {
        for kernels in [Kernels::Isotropic, Kernels::Anisotropic] {
            closed_ball(&SurfaceConfig {
                kernels,
                ..SurfaceConfig::default()
            });
        }
    }

    #[test]
    fn anisotropic_kernels_join_a_sparse_stream_that_round_ones_bead() {
        // A stream one particle wide, particles 3 spacings apart (a pour's thinning stream):
        // beyond the round kernel's reach, within the anisotropic neighbourhood (5 spacings).
        let h = 0.004;
        let pts: Vec<Vec3> = (0..30)
            .map(|i| Vec3::new(3.0 * h * i as f32, 0.0, 0.0))
            .collect();
        let pieces = |kernels| {
            let cfg = SurfaceConfig {
                kernels,
                ..SurfaceConfig::default()
            };
            reconstruct(&pts, h, &cfg).unwrap().pieces().len()
        };
        let (round, stretched) = (pieces(Kernels::Isotropic), pieces(Kernels::Anisotropic));
        assert_eq!(stretched, 1, "anisotropic: {stretched} pieces");
        assert_eq!(round, 30, "isotropic: {round} pieces");
    }

    #[test]
    fn anisotropic_surfaces_have_the_same_bits_for_any_thread_count() {
        let pts = ball(0.004, 0.02);
        let cfg = SurfaceConfig {
            kernels: Kernels::Anisotropic,
            ..SurfaceConfig::default()
        };
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let a = one.install(|| reconstruct(&pts, 0.004, &cfg).unwrap());
        let b = reconstruct(&pts, 0.004, &cfg).unwrap();
        assert_eq!(a.positions, b.positions);
        assert_eq!(a.triangles, b.triangles);
    }

    fn closed_ball(cfg: &SurfaceConfig) {
        let (h, radius) = (0.004, 0.03);
        let pts = ball(h, radius);
        let m = reconstruct(&pts, h, cfg).unwrap();
        assert!(m.triangles.len() > 1000);
        // Closed: every edge is shared by exactly two triangles.
        let mut edges = std::collections::HashMap::new();
        for t in &m.triangles {
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        assert!(edges.values().all(|&c| c == 2), "not watertight");
        // Outward winding, volume close to the particles' volume.
        let v = m.volume();
        let want = pts.len() as f64 * (h as f64).powi(3);
        assert!(v > 0.0 && (v - want).abs() / want < 0.12, "{v} vs {want}");
        // Normals point away from the centre.
        let c = Vec3::new(0.1, 0.0, 0.2);
        let outward = m
            .positions
            .iter()
            .zip(&m.normals)
            .filter(|(p, n)| (**p - c).dot(**n) > 0.0)
            .count();
        assert_eq!(outward, m.positions.len());
    }

    #[test]
    fn no_particles_no_surface() {
        assert!(reconstruct(&[], 0.004, &SurfaceConfig::default())
            .unwrap()
            .triangles
            .is_empty());
    }
}
