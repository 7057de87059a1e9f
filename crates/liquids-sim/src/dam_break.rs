//! Validation against the dam break of Martin & Moyce (1952): a column of liquid of width `a`
//! and height `2a` released in a tank; the surge front `Z = front / a` against
//! `T = t sqrt(2 g / a)`.
//!
//! The experiment was a 2-D column; here it is a slab of a few particle layers between
//! free-slip side walls. The front is measured on the floor (particles within three spacings of
//! it) from the column's back wall, and includes the half spacing a particle stands for.
//!
//! The release is instantaneous unless a gate speed is given (a plate against the column's
//! front face, lifted at constant speed). Beside the plain comparison, the report gives the
//! comparison with the experiment's time origin fitted ([`Alignment`]): how much of the error is
//! a delay in time rather than the shape of `Z(T)`.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use liquids_scene::{Cuboid, Pose, Sdf, Tank};
use serde::{Deserialize, Serialize};

use crate::collider::Collider;
use crate::pbf::{Fluid, SolverConfig, SolverStats};
use crate::{io_err, write_atomic, write_json, Error, Result, CODE_VERSION};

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
    /// Longest delay of the experiment's release the aligned comparison may assume, in units
    /// of `T` (see [`Alignment`]).
    #[serde(rename = "max_time_offset_T")]
    pub max_time_offset_t: f64,
    /// Speed (m/s) at which a gate holding the column is lifted from `t = 0`, or `None` for an
    /// instantaneous release. The gate is a plate against the column's front face, lifted
    /// vertically at constant speed (as in gated dam-break experiments); Martin & Moyce record
    /// no opening time, so the default is `None`.
    pub gate_speed_m_s: Option<f64>,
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
            max_time_offset_t: 0.5,
            gate_speed_m_s: None,
            solver: SolverConfig::default(),
        }
    }
}

impl DamBreakConfig {
    /// Particles across the column: `a_m` rounded to whole spacings (at least 2); the column
    /// simulated is this many spacings wide.
    pub fn column_particles(&self) -> usize {
        ((self.a_m / self.solver.spacing as f64).round() as usize).max(2)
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

/// Wall friction on the gate: none. A gate lifted past still liquid drags a viscous layer far
/// thinner than a particle; the solver's turbulent wall law would overstate it (at 3-5 m/s it
/// drags the whole front layer up).
const GATE_FRICTION: f32 = 0.0;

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

/// The comparison with the experiment's time origin as a free parameter.
///
/// The experiment's `t = 0` is the trigger of its release; how long the release took to free
/// the column is not recorded. The simulated release is instantaneous, so its time `t`
/// is compared with the experiment's `t + offset_s`, `offset_s` in `[0, max_time_offset_T /
/// sqrt(2 g / a)]` chosen to minimise the mean absolute relative error. This is reported beside
/// the plain comparison, never in its place: it shows how much of the error is a shift in
/// time and how much is the shape of `Z(T)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    /// Best delay of the experiment's release (s).
    pub offset_s: f64,
    /// The same in units of `T`.
    #[serde(rename = "offset_T")]
    pub offset_t: f64,
    /// Comparison at each tabulated `T` with that delay.
    pub comparison: Vec<Comparison>,
    /// Mean of `|relative_error|` with that delay.
    pub mean_abs_relative_error: f64,
}

/// Compares the sampled front (`(t_s, front_m, _)`, uniform in time from 0) with `reference`,
/// the experiment's release `offset_t` (units of `T`) after its time origin.
fn compare(
    samples: &[(f64, f64, f64)],
    reference: &[(f64, f64)],
    t_scale: f64,
    a: f64,
    offset_t: f64,
    t_end: f64,
) -> Vec<Comparison> {
    let dt = samples[1].0 - samples[0].0;
    reference
        .iter()
        .filter(|(t, _)| *t <= t_end)
        .map(|&(t, z)| {
            let time = ((t - offset_t) / t_scale).max(0.0);
            let k = ((time / dt).floor() as usize).min(samples.len() - 2);
            let w = (time - samples[k].0) / (samples[k + 1].0 - samples[k].0);
            let front = samples[k].1 * (1.0 - w) + samples[k + 1].1 * w;
            let zs = front / a;
            Comparison {
                t,
                z_reference: z,
                z_simulated: zs,
                relative_error: (zs - z) / z,
            }
        })
        .collect()
}

fn mean_abs_error(c: &[Comparison]) -> f64 {
    c.iter().map(|c| c.relative_error.abs()).sum::<f64>() / c.len().max(1) as f64
}

/// The best delay on a grid of `T / 1000` over `[0, cfg.max_time_offset_t]`.
fn align(
    samples: &[(f64, f64, f64)],
    reference: &[(f64, f64)],
    t_scale: f64,
    a: f64,
    cfg: &DamBreakConfig,
) -> Alignment {
    let steps = (cfg.max_time_offset_t * 1000.0).round() as usize;
    let at = |k: usize| {
        let offset = k as f64 / 1000.0;
        let c = compare(samples, reference, t_scale, a, offset, cfg.t_end);
        let e = mean_abs_error(&c);
        (offset, c, e)
    };
    let mut best = at(0);
    for k in 1..=steps {
        let next = at(k);
        if next.2 < best.2 {
            best = next;
        }
    }
    let (offset_t, comparison, mean_abs_relative_error) = best;
    Alignment {
        offset_s: offset_t / t_scale,
        offset_t,
        comparison,
        mean_abs_relative_error,
    }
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
    /// Mean of `|relative_error|` (the plain figure; see [`Limits`]).
    pub mean_abs_relative_error: f64,
    /// The same comparison with the experiment's time origin moved to fit best.
    pub aligned: Alignment,
    /// Wall time (s).
    pub wall_time_s: f64,
    /// What was checked and whether it passed (set by [`judge`]; absent in a bare run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub check: Option<Verdict>,
}

/// The limits `liquids validate dam-break` checks. Martin & Moyce did not record how long
/// their release took, so the plain comparison carries that unknown delay (the default
/// preset's front runs 9 % ahead for it, at every solver setting: BENCHMARKS.md). The check
/// therefore bounds the front's shape after the best delay (within `max_time_offset_T`), and
/// the plain error more loosely.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Largest mean |relative error| of the surge front with the experiment's release delay
    /// fitted (fraction).
    pub aligned_max: f64,
    /// Largest plain mean |relative error| (fraction).
    pub plain_max: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            aligned_max: 0.03,
            plain_max: 0.10,
        }
    }
}

/// The check's outcome, written into `dam-break.json` as `check`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// The limits applied.
    pub limits: Limits,
    /// Whether every condition held: aligned and plain errors within their limits, no leak.
    pub passed: bool,
    /// Each condition that failed, in words (empty when passed).
    pub failures: Vec<String>,
}

/// Judges `report` against `limits`.
pub fn judge(report: &DamBreakReport, limits: Limits) -> Verdict {
    let mut failures = Vec::new();
    let pct = |x: f64| format!("{:.2} %", 100.0 * x);
    if !(report.aligned.mean_abs_relative_error <= limits.aligned_max) {
        failures.push(format!(
            "time-aligned surge-front error {} > {}",
            pct(report.aligned.mean_abs_relative_error),
            pct(limits.aligned_max)
        ));
    }
    if !(report.mean_abs_relative_error <= limits.plain_max) {
        failures.push(format!(
            "plain surge-front error {} > {}",
            pct(report.mean_abs_relative_error),
            pct(limits.plain_max)
        ));
    }
    if report.leaked_particles > 0 {
        failures.push(format!("{} particles leaked", report.leaked_particles));
    }
    Verdict {
        limits,
        passed: failures.is_empty(),
        failures,
    }
}

/// Runs the dam break and compares its surge front with `reference` (`(T, Z)` rows).
pub fn run(
    cfg: &DamBreakConfig,
    reference: &[(f64, f64)],
    progress: &mut dyn FnMut(usize, usize),
) -> Result<DamBreakReport> {
    run_observed(cfg, reference, progress, &mut |_, _| {})
}

/// [`run`], calling `observe(t_s, fluid)` after every output sample (and at `t = 0`).
pub fn run_observed(
    cfg: &DamBreakConfig,
    reference: &[(f64, f64)],
    progress: &mut dyn FnMut(usize, usize),
    observe: &mut dyn FnMut(f64, &Fluid),
) -> Result<DamBreakReport> {
    cfg.solver.validate()?;
    if !(cfg.t_end.is_finite() && cfg.t_end > 0.0) || cfg.samples_per_t == 0 {
        return Err(Error::BadParameter {
            name: "t_end",
            value: cfg.t_end * cfg.samples_per_t as f64,
        });
    }
    if !(0.0..=cfg.t_end).contains(&cfg.max_time_offset_t) {
        return Err(Error::BadParameter {
            name: "max_time_offset_T",
            value: cfg.max_time_offset_t,
        });
    }
    let started = Instant::now();
    let s = cfg.solver.spacing;
    let nx = cfg.column_particles();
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
    let mut colliders = vec![
        Collider::fixed(
            "tank",
            Arc::new(tank),
            Pose::from_translation(Vec3::new(0.0, -0.5 + 0.5 * width, 0.0)),
        ),
        Collider::fixed("sides", Arc::new(sides), Pose::IDENTITY).with_friction(0.0),
    ];
    if let Some(speed) = cfg.gate_speed_m_s {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(Error::BadParameter {
                name: "gate_speed_m_s",
                value: speed,
            });
        }
        // A plate 4 spacings thick across the slab and the tank's height, its face at x = 0.
        let plate = Cuboid {
            min: Vec3::new(0.0, -1.0, 0.0),
            max: Vec3::new(4.0 * s, width + 1.0, tank.size.z),
        };
        let x0 = a as f32;
        colliders.push(
            Collider::new(
                "gate",
                Arc::new(plate),
                Arc::new(move |t| Pose::from_translation(Vec3::new(x0, 0.0, (speed * t) as f32))),
            )
            .with_friction(GATE_FRICTION),
        );
    }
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
    observe(0.0, &fluid);
    for k in 0..samples {
        fluid.advance(
            &colliders,
            k as f64 * dt,
            (k + 1) as f64 * dt,
            Some(&mut stats),
        )?;
        let (f, h) = measure(&fluid);
        out.push(((k + 1) as f64 * dt, f, h));
        observe((k + 1) as f64 * dt, &fluid);
        progress(k + 1, samples);
    }
    let comparison = compare(&out, reference, t_scale, a, 0.0, cfg.t_end);
    let mare = mean_abs_error(&comparison);
    let aligned = align(&out, reference, t_scale, a, cfg);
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
        aligned,
        wall_time_s: started.elapsed().as_secs_f64(),
        check: None,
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
    write_json(&path, report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_recovers_a_known_delay() {
        // A front Z = 1 + T^2 / 2 in T, sampled at 100 per unit T; the "experiment" is the same
        // front released 0.137 T late.
        let (a, t_scale) = (0.05, 20.0);
        let samples: Vec<(f64, f64, f64)> = (0..=400)
            .map(|k| {
                let t = k as f64 / 100.0;
                (t / t_scale, a * (1.0 + 0.5 * t * t), 0.0)
            })
            .collect();
        let reference: Vec<(f64, f64)> = [0.5, 1.0, 1.5, 2.0, 3.0]
            .iter()
            .map(|&t: &f64| (t, 1.0 + 0.5 * (t - 0.137f64).powi(2)))
            .collect();
        let cfg = DamBreakConfig {
            t_end: 4.0,
            ..Default::default()
        };
        let plain = compare(&samples, &reference, t_scale, a, 0.0, cfg.t_end);
        assert!(mean_abs_error(&plain) > 0.05);
        let al = align(&samples, &reference, t_scale, a, &cfg);
        assert!((al.offset_t - 0.137).abs() < 1e-9, "{}", al.offset_t);
        assert!((al.offset_s - 0.137 / t_scale).abs() < 1e-12);
        assert!(
            al.mean_abs_relative_error < 1e-3,
            "{}",
            al.mean_abs_relative_error
        );
        // The search never goes past its bound.
        let short = DamBreakConfig {
            max_time_offset_t: 0.1,
            ..cfg
        };
        assert!((align(&samples, &reference, t_scale, a, &short).offset_t - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_gate_that_has_barely_lifted_holds_the_column() {
        let reference = parse_reference(MARTIN_MOYCE_CSV).unwrap();
        let run_to = |gate: Option<f64>| {
            let cfg = DamBreakConfig {
                t_end: 0.8,
                gate_speed_m_s: gate,
                solver: SolverConfig {
                    spacing: 0.0057,
                    ..Default::default()
                },
                ..Default::default()
            };
            run(&cfg, &reference, &mut |_, _| {})
        };
        let free = run_to(None).unwrap();
        // 2 cm/s: the gate opens 0.9 mm by T = 0.8, a sixth of a particle spacing.
        let held = run_to(Some(0.02)).unwrap();
        let z = |r: &DamBreakReport| r.samples.last().unwrap().1 / r.a_m;
        assert!(z(&free) > 1.15, "{}", z(&free));
        // Pressed against the gate, the front layer may close in from half a spacing to the
        // wall margin (a quarter spacing): Z up to 1 + 0.25 s / a = 1.025.
        assert!(z(&held) < 1.03, "{}", z(&held));
        assert_eq!(held.leaked_particles, 0);
        for bad in [-1.0, 0.0, f64::NAN] {
            assert!(matches!(
                run_to(Some(bad)),
                Err(Error::BadParameter {
                    name: "gate_speed_m_s",
                    ..
                })
            ));
        }
        let bad = |cfg: DamBreakConfig| run(&cfg, &reference, &mut |_, _| {});
        for t_end in [0.0, -1.0, f64::INFINITY] {
            let r = bad(DamBreakConfig {
                t_end,
                ..Default::default()
            });
            assert!(matches!(r, Err(Error::BadParameter { name: "t_end", .. })));
        }
        for offset in [-0.1, 10.0, f64::NAN] {
            let r = bad(DamBreakConfig {
                max_time_offset_t: offset,
                ..Default::default()
            });
            assert!(matches!(
                r,
                Err(Error::BadParameter {
                    name: "max_time_offset_T",
                    ..
                })
            ));
        }
    }

    #[test]
    fn reference_table_parses() {
        let r = parse_reference(MARTIN_MOYCE_CSV).unwrap();
        assert_eq!(r.len(), 15);
        assert_eq!(r[0], (0.41, 1.11));
        assert!(parse_reference("T,Z\n1,x\n").is_err());
        assert!(parse_reference("# nothing\n").is_err());
    }
}
