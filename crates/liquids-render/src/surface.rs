//! The liquid's surface at one frame: an SPH density field of the particles, polygonised by
//! marching cubes (splashsurf_lib), with smooth area-weighted vertex normals.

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
}

impl Default for SurfaceConfig {
    fn default() -> Self {
        SurfaceConfig {
            support: 4.0,
            cube_size: 1.0,
            iso: 0.6,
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
    let mesh = &rec.mesh;
    let normals = mesh.vertex_normals();
    Ok(TriMesh {
        positions: mesh
            .vertices
            .iter()
            .map(|v| Vec3::new(v.x, v.y, v.z))
            .collect(),
        normals: normals.iter().map(|n| Vec3::new(n.x, n.y, n.z)).collect(),
        triangles: mesh.triangles.iter().map(|t| t.map(|i| i as u32)).collect(),
    })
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
        let (h, radius) = (0.004, 0.03);
        let pts = ball(h, radius);
        let m = reconstruct(&pts, h, &SurfaceConfig::default()).unwrap();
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
