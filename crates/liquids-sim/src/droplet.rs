//! Validation of surface tension against Rayleigh's oscillating drop (Rayleigh 1879; Lamb,
//! *Hydrodynamics* section 275): a sphere of liquid of radius `R` without gravity, given a
//! small `l = 2` (prolate) deformation, oscillates with period
//! `T = 2 pi sqrt(rho R^3 / (8 sigma))` (`omega^2 = l (l - 1) (l + 2) sigma / (rho R^3)`).
//!
//! The drop starts at rest as the lattice of particles inside a prolate spheroid of the
//! sphere's volume (semi-axes `R (1 + e)` and `R / sqrt(1 + e)`). Its semi-axes are measured
//! from the particles' second moments (`sqrt(5 <x^2>)` for a uniform ellipsoid), the
//! deformation `D = L_x - (L_y + L_z) / 2` sampled, and the period read from the times at
//! which `D` crosses its mean: the mean full period between crossings of the same direction,
//! averaged over both directions (so a bias of the drop's rest shape cancels). `R` in the
//! formula is the radius of the particles' own volume `N s^3`, not the one asked for.
//!
//! It tests the physics (the surface force and the density constraint together), not the
//! appearance.

use std::path::Path;
use std::time::Instant;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::pbf::{Fluid, SolverConfig, SolverStats};
use crate::{write_atomic, write_json, Error, Result, CODE_VERSION};

/// The smallest radius (in particle spacings) the test takes: below it the drop has no
/// interior and its surface is a shell of particles.
pub const MIN_RADIUS_SPACINGS: f64 = 4.0;

/// Droplet setup.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DropletConfig {
    /// Radius of the undeformed drop (m); at least [`MIN_RADIUS_SPACINGS`] spacings.
    pub radius_m: f64,
    /// Initial deformation `e` (fraction): the long semi-axis is `R (1 + e)`.
    pub amplitude: f64,
    /// Simulated duration in Rayleigh periods.
    pub periods: f64,
    /// Samples of the axes per Rayleigh period.
    pub samples_per_period: usize,
    /// Largest `|period / Rayleigh's - 1|` that passes (fraction).
    pub tolerance: f64,
    /// Solver parameters; gravity is set to 0. The default's surface tension is water's.
    pub solver: SolverConfig,
}

impl Default for DropletConfig {
    fn default() -> Self {
        DropletConfig {
            radius_m: 0.02,
            amplitude: 0.1,
            periods: 3.0,
            samples_per_period: 60,
            tolerance: 0.10,
            solver: SolverConfig {
                surface_tension: crate::pbf::WATER_SURFACE_TENSION,
                ..SolverConfig::default()
            },
        }
    }
}

/// The drop's semi-axes at one time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AxisSample {
    /// Time (s).
    pub t_s: f64,
    /// Semi-axes along x (the deformed axis), y and z (m).
    pub axes_m: [f64; 3],
    /// `L_x - (L_y + L_z) / 2` (m).
    pub deformation_m: f64,
}

/// `droplet.json`: what was run and measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DropletReport {
    /// Code version.
    pub code_version: String,
    /// The configuration run.
    pub config: DropletConfig,
    /// Equal-volume radius of the particles, `(3 N s^3 / (4 pi))^(1/3)` (m): the `R` of
    /// Rayleigh's formula.
    pub radius_m: f64,
    /// The radius in particle spacings.
    pub radius_spacings: f64,
    /// Particles.
    pub particles: usize,
    /// Surface tension (N/m).
    pub sigma_n_m: f64,
    /// Rest density (kg/m^3).
    pub density_kg_m3: f64,
    /// Measured period (s); `None` when the deformation did not oscillate (fewer than two
    /// crossings of its mean in the same direction).
    pub period_s: Option<f64>,
    /// `2 pi sqrt(rho R^3 / (8 sigma))` (s).
    pub rayleigh_period_s: f64,
    /// `period / rayleigh - 1`; `None` without a period.
    pub relative_error: Option<f64>,
    /// Crossings of the mean used for the period.
    pub crossings: usize,
    /// Ratio of the deformation's last full swing to its first (damping over the run).
    pub amplitude_ratio: f64,
    /// Particles farther than `1.5 R` from the drop's centre at the end: liquid the drop lost.
    pub particles_escaped: usize,
    /// Substeps taken.
    pub substeps: u64,
    /// Mean compression over the substeps.
    pub density_error_mean: f64,
    /// Whether a period was measured and `|relative_error| <= tolerance`.
    pub passed: bool,
    /// Wall-clock time (s).
    pub wall_time_s: f64,
    /// The axis time series (also written as `axes.csv`).
    #[serde(skip)]
    pub samples: Vec<AxisSample>,
}

/// `2 pi sqrt(rho R^3 / (8 sigma))` (s): Rayleigh's `l = 2` period.
pub fn rayleigh_period(rho: f64, radius: f64, sigma: f64) -> f64 {
    2.0 * std::f64::consts::PI * (rho * radius.powi(3) / (8.0 * sigma)).sqrt()
}

/// The lattice of spacing `s` inside the spheroid of semi-axes `a` (x) and `b` (y, z), centred
/// on the origin and symmetric about it.
fn spheroid(a: f64, b: f64, s: f64) -> Vec<Vec3> {
    let m = (a.max(b) / s).ceil() as i64 + 1;
    let mut v = Vec::new();
    for k in -m..m {
        for j in -m..m {
            for i in -m..m {
                let p = [
                    (i as f64 + 0.5) * s,
                    (j as f64 + 0.5) * s,
                    (k as f64 + 0.5) * s,
                ];
                if (p[0] / a).powi(2) + (p[1] / b).powi(2) + (p[2] / b).powi(2) <= 1.0 {
                    v.push(Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32));
                }
            }
        }
    }
    v
}

fn axes(x: &[Vec3], t: f64) -> AxisSample {
    let n = x.len().max(1) as f64;
    let mut c = [0.0f64; 3];
    for p in x {
        for (ck, pk) in c.iter_mut().zip(p.to_array()) {
            *ck += pk as f64;
        }
    }
    c.iter_mut().for_each(|ck| *ck /= n);
    let mut m2 = [0.0f64; 3];
    for p in x {
        for ((mk, pk), ck) in m2.iter_mut().zip(p.to_array()).zip(c) {
            *mk += (pk as f64 - ck).powi(2);
        }
    }
    let axes_m = m2.map(|m| (5.0 * m / n).sqrt());
    AxisSample {
        t_s: t,
        axes_m,
        deformation_m: axes_m[0] - 0.5 * (axes_m[1] + axes_m[2]),
    }
}

/// The period of `samples`' deformation and the crossings it used, or `None` with fewer than
/// two crossings of the same direction.
pub fn measure_period(samples: &[AxisSample]) -> Option<(f64, usize)> {
    let n = samples.len() as f64;
    let mean = samples.iter().map(|s| s.deformation_m).sum::<f64>() / n;
    let (mut up, mut down) = (Vec::new(), Vec::new());
    for w in samples.windows(2) {
        let (a, b) = (w[0].deformation_m - mean, w[1].deformation_m - mean);
        if (a < 0.0) != (b < 0.0) && a != b {
            let t = w[0].t_s + (w[1].t_s - w[0].t_s) * a / (a - b);
            if a < 0.0 {
                up.push(t);
            } else {
                down.push(t);
            }
        }
    }
    let full = |c: &[f64]| (c.len() >= 2).then(|| (c[c.len() - 1] - c[0]) / (c.len() - 1) as f64);
    let periods: Vec<f64> = [full(&up), full(&down)].into_iter().flatten().collect();
    if periods.is_empty() {
        return None;
    }
    Some((
        periods.iter().sum::<f64>() / periods.len() as f64,
        up.len() + down.len(),
    ))
}

/// Checks the setup: a positive surface tension, a radius of at least
/// [`MIN_RADIUS_SPACINGS`] spacings, a usable amplitude and duration.
pub fn validate(cfg: &DropletConfig) -> Result<()> {
    cfg.solver.validate()?;
    if cfg.solver.surface_tension <= 0.0 {
        return Err(Error::BadParameter {
            name: "surface_tension (the droplet needs a positive one)",
            value: cfg.solver.surface_tension as f64,
        });
    }
    let spacings = cfg.radius_m / cfg.solver.spacing as f64;
    if !(spacings.is_finite() && spacings >= MIN_RADIUS_SPACINGS) {
        return Err(Error::BadParameter {
            name: "radius_m (at least 4 particle spacings)",
            value: cfg.radius_m,
        });
    }
    if !(cfg.amplitude.is_finite() && cfg.amplitude > 0.0 && cfg.amplitude < 0.5) {
        return Err(Error::BadParameter {
            name: "amplitude (0 < e < 0.5)",
            value: cfg.amplitude,
        });
    }
    if !(cfg.periods.is_finite() && cfg.periods >= 1.5) || cfg.samples_per_period < 8 {
        return Err(Error::BadParameter {
            name: "periods (at least 1.5, 8 samples each)",
            value: cfg.periods,
        });
    }
    Ok(())
}

/// Runs the drop; `progress(done, total)` after each sample.
pub fn run(cfg: &DropletConfig, progress: &mut dyn FnMut(usize, usize)) -> Result<DropletReport> {
    validate(cfg)?;
    let started = Instant::now();
    let mut solver = cfg.solver.clone();
    solver.gravity = 0.0;
    let s = solver.spacing as f64;
    let (a, b) = (
        cfg.radius_m * (1.0 + cfg.amplitude),
        cfg.radius_m / (1.0 + cfg.amplitude).sqrt(),
    );
    let x = spheroid(a, b, s);
    let particles = x.len();
    let radius = (3.0 * particles as f64 * s.powi(3) / (4.0 * std::f64::consts::PI)).cbrt();
    let (rho, sigma) = (solver.density as f64, solver.surface_tension as f64);
    let rayleigh = rayleigh_period(rho, radius, sigma);
    let mut fluid = Fluid::new(x, solver)?;
    let total = (cfg.periods * cfg.samples_per_period as f64).ceil() as usize;
    let dt = rayleigh / cfg.samples_per_period as f64;
    let mut stats = SolverStats::default();
    let mut samples = vec![axes(&fluid.x, 0.0)];
    for k in 0..total {
        let (t0, t1) = (k as f64 * dt, (k + 1) as f64 * dt);
        fluid.advance(&[], t0, t1, Some(&mut stats))?;
        samples.push(axes(&fluid.x, t1));
        progress(k + 1, total);
    }
    let measured = measure_period(&samples);
    let centre = fluid.x.iter().copied().sum::<Vec3>() / particles.max(1) as f32;
    let particles_escaped = fluid
        .x
        .iter()
        .filter(|p| (**p - centre).length() as f64 > 1.5 * radius)
        .count();
    let swing = |w: &[AxisSample]| {
        let (lo, hi) = w.iter().fold((f64::MAX, f64::MIN), |(lo, hi), s| {
            (lo.min(s.deformation_m), hi.max(s.deformation_m))
        });
        hi - lo
    };
    let per = cfg.samples_per_period;
    let amplitude_ratio = swing(&samples[samples.len() - per..]) / swing(&samples[..per + 1]);
    let relative_error = measured.map(|(p, _)| p / rayleigh - 1.0);
    Ok(DropletReport {
        code_version: CODE_VERSION.into(),
        config: cfg.clone(),
        radius_m: radius,
        radius_spacings: radius / s,
        particles,
        sigma_n_m: sigma,
        density_kg_m3: rho,
        period_s: measured.map(|(p, _)| p),
        rayleigh_period_s: rayleigh,
        relative_error,
        crossings: measured.map_or(0, |(_, c)| c),
        amplitude_ratio,
        particles_escaped,
        substeps: stats.substeps,
        density_error_mean: stats.density_error_mean(),
        passed: relative_error.is_some_and(|e| e.abs() <= cfg.tolerance),
        wall_time_s: started.elapsed().as_secs_f64(),
        samples,
    })
}

/// Writes `DIR/droplet.json` and `DIR/axes.csv` (`t_s,x_m,y_m,z_m,deformation_m`).
pub fn write(report: &DropletReport, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(crate::io_err(dir))?;
    let path = dir.join("droplet.json");
    write_json(&path, report)?;
    let mut csv = String::from("t_s,x_m,y_m,z_m,deformation_m\n");
    for s in &report.samples {
        csv.push_str(&format!(
            "{:.6},{:.7},{:.7},{:.7},{:.7}\n",
            s.t_s, s.axes_m[0], s.axes_m[1], s.axes_m[2], s.deformation_m
        ));
    }
    write_atomic(&dir.join("axes.csv"), csv.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_period_of_a_sampled_cosine_is_found_despite_a_bias() {
        let t_true = 0.37;
        let samples: Vec<AxisSample> = (0..400)
            .map(|k| {
                let t = k as f64 * 0.004;
                let d = 0.002
                    + 0.01 * (-0.3 * t).exp() * (2.0 * std::f64::consts::PI * t / t_true).cos();
                AxisSample {
                    t_s: t,
                    axes_m: [0.0; 3],
                    deformation_m: d,
                }
            })
            .collect();
        let (p, n) = measure_period(&samples).unwrap();
        assert!((p / t_true - 1.0).abs() < 0.01, "{p}");
        assert!(n >= 8);
    }

    #[test]
    fn a_drop_below_four_spacings_is_refused() {
        let cfg = DropletConfig {
            radius_m: 0.009,
            solver: SolverConfig {
                spacing: 0.0024,
                surface_tension: 0.0728,
                ..Default::default()
            },
            ..Default::default()
        };
        let e = validate(&cfg).unwrap_err().to_string();
        assert!(e.contains("radius_m"), "{e}");
        let cfg = DropletConfig {
            solver: SolverConfig {
                surface_tension: 0.0,
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(validate(&cfg)
            .unwrap_err()
            .to_string()
            .contains("surface_tension"));
    }

    #[test]
    fn the_initial_spheroid_keeps_the_spheres_volume() {
        let (r, s, e) = (0.02, 0.002, 0.1);
        let x = spheroid(r * (1.0 + e), r / (1.0f64 + e).sqrt(), s);
        let v = x.len() as f64 * s.powi(3);
        let sphere = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
        assert!((v / sphere - 1.0).abs() < 0.03, "{}", v / sphere);
        let a = axes(&x, 0.0);
        assert!(a.axes_m[0] > a.axes_m[1] && (a.axes_m[1] - a.axes_m[2]).abs() < 1e-9);
    }
}
