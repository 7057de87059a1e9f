//! Validation against the dam break of Martin & Moyce (1952): a column of liquid of width `a`
//! and height `2a` released in a tank; the surge front `Z = front / a` against
//! `T = t sqrt(2 g / a)`.
//!
//! The experiment was a 2-D column; here it is a slab of a few particle layers between
//! free-slip side walls. The front is measured on the floor (particles within three spacings of
//! it) from the column's back wall, and includes the half spacing a particle stands for.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use liquids_scene::{Pose, Sdf, Tank};
use serde::{Deserialize, Serialize};

use crate::collider::Collider;
use crate::pbf::{Fluid, SolverConfig, SolverStats};
use crate::{io_err, write_atomic, Error, Result, CODE_VERSION};

/// The surge-front table of Martin & Moyce (1952), as shipped in `data/`.
pub const MARTIN_MOYCE_CSV: &str = include_str!("../data/martin-moyce-1952-surge-front.csv");

/// Parses a `T,Z` table (comments start with `#`, an optional header line).
pub fn parse_reference(text: &str) -> std::result::Result<Vec<(f64, f64)>, String> {
    let mut v = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with(|c: char| c.is_alphabetic())
        {
            continue;
        }
        let mut it = line.split(',').map(|s| s.trim().parse::<f64>());
        match (it.next(), it.next()) {
            (Some(Ok(t)), Some(Ok(z))) => v.push((t, z)),
            _ => return Err(format!("line {}: expected 'T,Z', got '{line}'", k + 1)),
        }
    }
    if v.is_empty() {
        return Err("no data rows".into());
    }
    Ok(v)
}

/// Dam-break setup.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DamBreakConfig {
    /// Column width `a` (m); the experiment's 2.25 in. Rounded to whole particle spacings.
    pub a_m: f64,
    /// Slab thickness across the tank, as a multiple of `a`.
    pub depth: f64,
    /// Tank length as a multiple of `a`.
    pub tank_length: f64,
    /// Simulate up to this dimensionless time `T`.
    pub t_end: f64,
    /// Output samples per unit of `T`.
    pub samples_per_t: usize,
    /// Solver parameters.
    pub solver: SolverConfig,
}

impl Default for DamBreakConfig {
    fn default() -> Self {
        DamBreakConfig {
            a_m: 0.05715,
            depth: 0.25,
            tank_length: 8.0,
            t_end: 3.6,
            samples_per_t: 50,
            solver: SolverConfig::default(),
        }
    }
}

/// The two planes `y = 0` and `y = width` bounding the slab, solid outside it.
#[derive(Clone, Copy, Debug)]
struct SymmetryPlanes {
    width: f32,
    height: f32,
    length: f32,
}

impl Sdf for SymmetryPlanes {
    fn distance(&self, p: Vec3) -> (f32, Vec3) {
        if p.y < 0.5 * self.width {
            (p.y, Vec3::Y)
        } else {
            (self.width - p.y, -Vec3::Y)
        }
    }

    fn bounds(&self) -> liquids_scene::Aabb {
        liquids_scene::Aabb {
            min: Vec3::new(-1.0, -1.0, -1.0),
            max: Vec3::new(self.length + 1.0, self.width + 1.0, self.height + 1.0),
        }
    }
}

/// One row of the comparison with the experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Dimensionless time.
    #[serde(rename = "T")]
    pub t: f64,
    /// Experiment's `Z`.
    pub z_reference: f64,
    /// Simulated `Z`.
    pub z_simulated: f64,
    /// `(simulated - reference) / reference`.
    pub relative_error: f64,
}

/// The dam-break result, written to `dam-break.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DamBreakReport {
    /// Code that produced it.
    pub code_version: String,
    /// Column width used (m).
    pub a_m: f64,
    /// Configuration.
    pub config: DamBreakConfig,
    /// Particles.
    pub particles: usize,
    /// Substeps.
    pub substeps: u64,
    /// Mean compression over substeps.
    pub density_error_mean: f64,
    /// Particles ever inside a wall.
    pub leaked_particles: u64,
    /// `(t_s, front_m, height_m)` samples.
    #[serde(skip)]
    pub samples: Vec<(f64, f64, f64)>,
    /// Comparison at each tabulated `T`.
    pub comparison: Vec<Comparison>,
    /// Mean of `|relative_error|`.
    pub mean_abs_relative_error: f64,
    /// Wall time (s).
    pub wall_time_s: f64,
}

/// Runs the dam break and compares its surge front with `reference` (`(T, Z)` rows).
pub fn run(
    cfg: &DamBreakConfig,
    reference: &[(f64, f64)],
    progress: &mut dyn FnMut(usize, usize),
) -> Result<DamBreakReport> {
    cfg.solver.validate()?;
    let started = Instant::now();
    let s = cfg.solver.spacing;
    let nx = ((cfg.a_m / s as f64).round() as usize).max(2);
    let a = nx as f64 * s as f64;
    let nz = 2 * nx;
    let ny = ((cfg.depth * a / s as f64).round() as usize).max(3);
    // Floor and end walls are real (with friction); the two side planes of the slab are
    // symmetry planes of the 2-D experiment (free-slip).
    let width = ny as f32 * s;
    let tank = Tank {
        size: Vec3::new((cfg.tank_length * a) as f32, 1.0, (2.5 * a) as f32),
        thickness: 4.0 * s,
    };
    let sides = SymmetryPlanes {
        width,
        height: tank.size.z,
        length: tank.size.x,
    };
    let colliders = vec![
        Collider::fixed(
            "tank",
            Arc::new(tank),
            Pose::from_translation(Vec3::new(0.0, -0.5 + 0.5 * width, 0.0)),
        ),
        Collider::fixed("sides", Arc::new(sides), Pose::IDENTITY).with_friction(0.0),
    ];
    let mut x = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                x.push((Vec3::new(i as f32, j as f32, k as f32) + 0.5) * s);
            }
        }
    }
    let mut fluid = Fluid::new(x, cfg.solver.clone())?;
    let g = cfg.solver.gravity as f64;
    let t_scale = (2.0 * g / a).sqrt();
    let samples = (cfg.t_end * cfg.samples_per_t as f64).ceil() as usize;
    let dt = cfg.t_end / t_scale / samples as f64;
    let measure = |f: &Fluid| {
        let floor = 3.0 * s;
        let front =
            f.x.iter()
                .filter(|p| p.z < floor)
                .map(|p| p.x)
                .fold(0.0f32, f32::max)
                + 0.5 * s;
        let height =
            f.x.iter()
                .filter(|p| p.x < 2.0 * s)
                .map(|p| p.z)
                .fold(0.0f32, f32::max)
                + 0.5 * s;
        (front as f64, height as f64)
    };
    let mut stats = SolverStats::default();
    let mut out = Vec::with_capacity(samples + 1);
    let (f0, h0) = measure(&fluid);
    out.push((0.0, f0, h0));
    for k in 0..samples {
        fluid.advance(
            &colliders,
            k as f64 * dt,
            (k + 1) as f64 * dt,
            Some(&mut stats),
        )?;
        let (f, h) = measure(&fluid);
        out.push(((k + 1) as f64 * dt, f, h));
        progress(k + 1, samples);
    }
    let comparison: Vec<Comparison> = reference
        .iter()
        .filter(|(t, _)| *t <= cfg.t_end)
        .map(|&(t, z)| {
            let time = t / t_scale;
            let k = ((time / dt).floor() as usize).min(out.len() - 2);
            let w = (time - out[k].0) / (out[k + 1].0 - out[k].0);
            let front = out[k].1 * (1.0 - w) + out[k + 1].1 * w;
            let zs = front / a;
            Comparison {
                t,
                z_reference: z,
                z_simulated: zs,
                relative_error: (zs - z) / z,
            }
        })
        .collect();
    let mare = comparison
        .iter()
        .map(|c| c.relative_error.abs())
        .sum::<f64>()
        / comparison.len().max(1) as f64;
    Ok(DamBreakReport {
        code_version: CODE_VERSION.into(),
        a_m: a,
        config: cfg.clone(),
        particles: fluid.len(),
        substeps: stats.substeps,
        density_error_mean: stats.density_error_mean(),
        leaked_particles: stats.ever_inside.iter().filter(|b| **b).count() as u64,
        samples: out,
        comparison,
        mean_abs_relative_error: mare,
        wall_time_s: started.elapsed().as_secs_f64(),
    })
}

/// Writes `dam-break.csv` (`t_s,front_m,height_m`) and `dam-break.json` into `dir`.
pub fn write(report: &DamBreakReport, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let mut csv = String::from("t_s,front_m,height_m\n");
    for (t, f, h) in &report.samples {
        csv.push_str(&format!("{t:.6},{f:.6},{h:.6}\n"));
    }
    write_atomic(&dir.join("dam-break.csv"), csv.as_bytes())?;
    let path = dir.join("dam-break.json");
    let json = serde_json::to_vec_pretty(report).map_err(|source| Error::Json {
        path: path.clone(),
        source,
    })?;
    write_atomic(&path, &json)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_table_parses() {
        let r = parse_reference(MARTIN_MOYCE_CSV).unwrap();
        assert_eq!(r.len(), 15);
        assert_eq!(r[0], (0.41, 1.11));
        assert!(parse_reference("T,Z\n1,x\n").is_err());
        assert!(parse_reference("# nothing\n").is_err());
    }
}
