//! Position-based fluids (Macklin & Mueller, SIGGRAPH 2013) with signed-distance boundaries.
//!
//! Each substep: predict positions under gravity; find neighbours; iterate Jacobi projections of
//! the unilateral density constraints `C_i = max(rho_i / rho_0 - 1, 0)` until the mean
//! compression falls below a tolerance; derive velocities from the positions; smooth them with
//! XSPH viscosity; add surface tension ([`crate::csf`], refreshed once per capillary time) and,
//! when switched on, adhesion ([`crate::akinci`]).
//! Walls enter the density sum through [`WallFraction`] (the share of each
//! particle's kernel that lies inside the wall), so the constraint itself pushes liquid off the
//! walls, and every position update goes through continuous collision against each collider
//! ([`crate::collider`]), so no particle centre ever enters a wall.
//!
//! Everything per particle is a pure function of the previous state, and every sum over
//! neighbours runs in a fixed order, so results are bitwise identical whatever the number of
//! threads.

use glam::{Vec3, Vec3A};
use liquids_scene::Pose;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::akinci::Adhesion;
use crate::collider::{resolve, resolve_probed, Collider, Placed, Probe, CLEARANCE_SLACK};
use crate::csf::Csf;
use crate::kernel::{CubicSpline, WallFraction};
use crate::neighbors::{split_mut, Neighbors};
use crate::{Error, Result};

/// At most this many colliders take part in one simulation.
pub const MAX_COLLIDERS: usize = 6;

/// Particles per parallel work item.
const CHUNK: usize = 64;

/// Solver parameters. Lengths in metres, times in seconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverConfig {
    /// Particle spacing at rest (m): each particle stands for `spacing^3` of liquid.
    pub spacing: f32,
    /// Kernel support radius as a multiple of the spacing (2 gives ~33 neighbours).
    pub support: f32,
    /// Courant number: the fastest particle moves at most `cfl * spacing` per substep.
    pub cfl: f32,
    /// Longest substep (s).
    pub max_substep: f32,
    /// Fewest density iterations per substep.
    pub min_iterations: u32,
    /// Most density iterations per substep.
    pub max_iterations: u32,
    /// Iterate until the mean compression `mean(max(rho/rho_0 - 1, 0))` is below this.
    pub density_tolerance: f32,
    /// Constraint-force mixing (relaxation) as a fraction of a typical constraint gradient
    /// norm; softens the projection near singular configurations.
    pub relaxation: f32,
    /// Successive over-relaxation of the Jacobi density projection (1 = none, < 2).
    pub over_relaxation: f32,
    /// XSPH viscosity coefficient (dimensionless).
    pub xsph: f32,
    /// Skin-friction coefficient `C_f` of the walls (dimensionless): the wall layer of particles
    /// feels the shear stress `tau = rho C_f |u| u` of a turbulent boundary layer on a smooth wall
    /// (0.004, textbook value for Re ~ 1e5; Schlichting), `u` the velocity relative to the wall.
    /// 0 makes the walls free-slip.
    pub wall_friction: f32,
    /// Particle centres stay this far from every wall, as a multiple of the spacing. The
    /// density constraint already holds liquid at half a spacing from walls; this hard limit
    /// only catches what overshoots.
    pub wall_margin: f32,
    /// Gravity (m/s^2), along `-z`.
    pub gravity: f32,
    /// A particle faster than this (m/s) means the solver blew up.
    pub max_speed: f32,
    /// Rest density of the liquid (kg/m^3); water's 1000. Enters only the surface forces.
    #[serde(default = "water_density")]
    pub density: f32,
    /// Surface tension `sigma` (N/m): the continuum surface force of [`crate::csf`]. Water's
    /// 0.0728 ([`WATER_SURFACE_TENSION`]) by default; 0 switches it off. A `sim.json` written
    /// before the field existed reads as 0, which is what those simulations had.
    #[serde(default)]
    pub surface_tension: f32,
    /// Work of adhesion between the liquid and every solid (N/m), `sigma (1 + cos theta)` for
    /// contact angle `theta` (Young-Dupre; [`crate::akinci::work_of_adhesion`]): water on
    /// glazed ceramic at [`GLAZE_CONTACT_ANGLE_DEG`] is 0.136. Off (0) by default: at 0.136 the
    /// issue-14 pour ran down the cup's outside (7.1 % of the liquid on the table, against
    /// 0.8 % without; ARCHITECTURE.md, "Surface tension"). A `sim.json` written before the
    /// field existed reads as 0.
    #[serde(default)]
    pub adhesion: f32,
}

fn water_density() -> f32 {
    1000.0
}

/// Water's surface tension at 20 C (N/m).
pub const WATER_SURFACE_TENSION: f32 = 0.0728;

/// Water on glazed ceramic: contact angle (degrees). Clean glazes are hydrophilic; water
/// wets them (published static angles on clean glazed tile and glass are 20-40 degrees).
pub const GLAZE_CONTACT_ANGLE_DEG: f64 = 30.0;

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig {
            spacing: 0.0024,
            support: 2.0,
            cfl: 1.0,
            max_substep: 1.0 / 480.0,
            min_iterations: 2,
            max_iterations: 40,
            density_tolerance: 0.008,
            relaxation: 0.02,
            over_relaxation: 1.0,
            xsph: 0.01,
            wall_friction: 0.004,
            wall_margin: 0.25,
            gravity: 9.81,
            max_speed: 20.0,
            density: water_density(),
            surface_tension: WATER_SURFACE_TENSION,
            adhesion: 0.0,
        }
    }
}

impl SolverConfig {
    /// Checks that every parameter is usable.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f32, name: &'static str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::BadParameter {
                    name,
                    value: v as f64,
                })
            }
        };
        pos(self.spacing, "spacing")?;
        pos(self.support, "support")?;
        pos(self.cfl, "cfl")?;
        pos(self.max_substep, "max_substep")?;
        pos(self.density_tolerance, "density_tolerance")?;
        pos(self.max_speed, "max_speed")?;
        pos(self.density, "density")?;
        for (v, name) in [
            (self.surface_tension, "surface_tension"),
            (self.adhesion, "adhesion"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::BadParameter {
                    name,
                    value: v as f64,
                });
            }
        }
        if self.max_iterations == 0 || self.min_iterations > self.max_iterations {
            return Err(Error::BadParameter {
                name: "max_iterations",
                value: self.max_iterations as f64,
            });
        }
        Ok(())
    }
}

/// Running figures of a simulation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SolverStats {
    /// Substeps taken.
    pub substeps: u64,
    /// Density iterations taken, summed over substeps.
    pub iterations: u64,
    /// Sum over substeps of the mean compression (for the mean).
    pub density_error_sum: f64,
    /// Largest mean compression of any substep.
    pub density_error_max: f64,
    /// Largest particle speed seen (m/s).
    pub max_speed: f64,
    /// Per collider: particle-substeps with a centre inside the solid.
    pub wall_violations: Vec<u64>,
    /// Per particle: whether its centre was ever inside a solid.
    pub ever_inside: Vec<bool>,
}

impl SolverStats {
    /// Mean compression over the substeps.
    pub fn density_error_mean(&self) -> f64 {
        if self.substeps == 0 {
            0.0
        } else {
            self.density_error_sum / self.substeps as f64
        }
    }
}

/// The liquid: particle positions and velocities, and the solver that advances them.
#[derive(Clone, Debug)]
pub struct Fluid {
    /// Positions (m).
    pub x: Vec<Vec3>,
    /// Velocities (m/s).
    pub v: Vec<Vec3>,
    cfg: SolverConfig,
    kernel: CubicSpline,
    wall: WallFraction,
    /// Kernel volume of a particle: `1 / sum_j W` over a rest lattice, so that a cubic lattice at
    /// the rest spacing has exactly the rest density.
    volume: f32,
    epsilon: f32,
    /// Surface tension; `None` when it is 0.
    tension: Option<Csf>,
    /// The surface-tension accelerations (m/s^2) last computed, per particle.
    tension_acc: Vec<Vec3>,
    /// Time (s) since they were computed.
    tension_age: f64,
    /// Adhesion to the solids; `None` when it is 0.
    adhesion: Option<Adhesion>,
    /// What the last substep knew of the distance to the solids at its end.
    clearance: Option<Clearance>,
    /// The per-pair buffers of the last substep, kept for the next: every pair's entries are
    /// written by the first density pass before anything reads them, so they need no
    /// clearing (zeroing them anew each substep was a sixth of the solver's serial time).
    pairs: PairBuffers,
}

/// Per neighbour pair: the kernel gradient and `V W`.
#[derive(Clone, Debug, Default)]
struct PairBuffers {
    grads: Vec<Vec3A>,
    weights: Vec<f32>,
}

/// Lower bounds of each particle's distance to each solid (m), for the positions `x` (m) and
/// the solids at `poses`: the next substep's collision uses them where the positions still
/// match, less how far a changed pose moves each particle in the solid's frame.
#[derive(Clone, Debug)]
struct Clearance {
    x: Vec<Vec3>,
    poses: Vec<Pose>,
    lower: Vec<[f32; MAX_COLLIDERS]>,
}

/// Distance and normal to each solid (m, unit) at the start of a substep's iterations.
type StartDistance = ([f32; MAX_COLLIDERS], [Vec3; MAX_COLLIDERS]);

struct Density {
    lambda: f32,
    compression: f32,
    wall_gradient: Vec3,
    /// Lower bounds of the distance to each solid.
    dist: [f32; MAX_COLLIDERS],
}

impl Fluid {
    /// A fluid of particles at rest at `positions`.
    pub fn new(positions: Vec<Vec3>, cfg: SolverConfig) -> Result<Fluid> {
        cfg.validate()?;
        let h = cfg.support * cfg.spacing;
        let kernel = CubicSpline::new(h);
        let s = cfg.spacing;
        let reach = (cfg.support.ceil() as i32) + 1;
        let mut sum = 0.0f64;
        let mut grad_sq = 0.0f64;
        for i in -reach..=reach {
            for j in -reach..=reach {
                for k in -reach..=reach {
                    let r = Vec3::new(i as f32, j as f32, k as f32) * s;
                    let d = r.length();
                    sum += kernel.value(d) as f64;
                    if d > 0.0 {
                        grad_sq += (kernel.derivative(d) as f64).powi(2);
                    }
                }
            }
        }
        let volume = (1.0 / sum) as f32;
        let wall = WallFraction::new(&kernel, s, volume);
        // Typical denominator of lambda: sum of squared gradients at rest, twice.
        let epsilon = cfg.relaxation * 2.0 * (volume as f64 * volume as f64 * grad_sq) as f32;
        let n = positions.len();
        let tension = (cfg.surface_tension > 0.0)
            .then(|| Csf::new(cfg.surface_tension as f64, cfg.density as f64, s));
        let adhesion = (cfg.adhesion > 0.0)
            .then(|| Adhesion::new(cfg.adhesion as f64, cfg.density as f64, s, h));
        Ok(Fluid {
            x: positions,
            v: vec![Vec3::ZERO; n],
            cfg,
            kernel,
            wall,
            volume,
            epsilon,
            tension,
            tension_acc: Vec::new(),
            tension_age: 0.0,
            adhesion,
            clearance: None,
            pairs: PairBuffers::default(),
        })
    }

    /// The solver parameters.
    pub fn config(&self) -> &SolverConfig {
        &self.cfg
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Rest volume of one particle (m^3).
    pub fn particle_volume(&self) -> f64 {
        (self.cfg.spacing as f64).powi(3)
    }

    /// The substep length the Courant condition allows now (s).
    fn stable_dt(&self) -> f32 {
        let vmax = self.v.iter().map(|v| v.length()).fold(0.0f32, f32::max);
        let vmax = vmax + self.cfg.gravity * self.cfg.max_substep;
        let mut dt = (self.cfg.cfl * self.cfg.spacing / vmax.max(1e-6)).min(self.cfg.max_substep);
        if self.cfg.surface_tension > 0.0 {
            dt = dt.min(self.capillary_time());
        }
        dt
    }

    /// Brackbill et al. 1992's capillary time step (s), `sqrt(rho s^3 / (2 pi sigma))`: the
    /// period of a capillary wave of the spacing's wavelength; infinite without surface
    /// tension.
    fn capillary_time(&self) -> f32 {
        let s = self.cfg.spacing;
        (self.cfg.density * s * s * s / (2.0 * std::f32::consts::PI * self.cfg.surface_tension))
            .sqrt()
    }

    /// Advances from `t0` to `t1` (s) in substeps of equal length.
    pub fn advance(
        &mut self,
        colliders: &[Collider],
        t0: f64,
        t1: f64,
        stats: Option<&mut SolverStats>,
    ) -> Result<()> {
        if colliders.len() > MAX_COLLIDERS {
            return Err(Error::TooManyColliders(colliders.len()));
        }
        let span = t1 - t0;
        if span <= 0.0 {
            return Ok(());
        }
        let n = (span / self.stable_dt() as f64).ceil().max(1.0) as usize;
        let dt = span / n as f64;
        let mut stats = stats;
        for k in 0..n {
            let t = t0 + k as f64 * dt;
            self.substep(colliders, t, dt, stats.as_deref_mut())?;
        }
        Ok(())
    }

    fn substep(
        &mut self,
        colliders: &[Collider],
        t: f64,
        dt64: f64,
        stats: Option<&mut SolverStats>,
    ) -> Result<()> {
        let dt = dt64 as f32;
        let cfg = &self.cfg;
        let h = self.kernel.support();
        let margin = cfg.wall_margin * cfg.spacing;
        let from: Vec<Placed> = colliders.iter().map(|c| Placed::at(c, t)).collect();
        let to: Vec<Placed> = colliders.iter().map(|c| Placed::at(c, t + dt64)).collect();
        let g = Vec3::new(0.0, 0.0, -cfg.gravity);

        // Predict, with continuous collision against the moving solids; then the distance
        // and normal to each solid at the start of the iterations. Within the substep the wall
        // term uses their first-order expansion (displacements are a small fraction of a
        // spacing); the collision test uses the rigorous bound `d0 - |moved|`. The last
        // substep's bounds, where they hold for these positions (less what a changed pose
        // moves them in the solid's frame), let the collision skip evaluating the solids, and
        // where they show a solid beyond the kernel's reach they stand for its distance (with a
        // zero normal, as beyond its bounds); the distances the collision evaluated at the
        // predicted positions are not evaluated again.
        let far = h + margin;
        let v_pred: Vec<Vec3> = self.v.par_iter().map(|v| *v + g * dt).collect();
        let clear = self.clearance.as_ref().filter(|c| c.x == self.x);
        // A moving solid's pose at this substep's start can differ from the last substep's
        // end in the last bits of the time; a bound then loses how far that moves the particle
        // in the solid's frame (1-Lipschitz again), plus the round-off slack.
        let (mut xp, start_dist): (Vec<Vec3>, Vec<StartDistance>) = self
            .x
            .par_iter()
            .with_min_len(CHUNK)
            .zip(&v_pred)
            .enumerate()
            .map(|(i, (&x, &v))| {
                let p0 = x + v * dt;
                let mut p = p0;
                let mut probes = [Probe::Nothing; MAX_COLLIDERS];
                for (b, (f, tt)) in from.iter().zip(&to).enumerate() {
                    let clear_a = match clear.and_then(|c| Some((c, c.poses.get(b)?))) {
                        Some((c, pose)) if *pose == f.pose => c.lower[i][b],
                        Some((c, pose)) => {
                            let shift = (f.pose.inverse_apply(x) - pose.inverse_apply(x)).length();
                            c.lower[i][b] - shift - CLEARANCE_SLACK
                        }
                        _ => f32::NEG_INFINITY,
                    };
                    let (q, probe) = resolve_probed(
                        f.shape, &f.bounds, &f.pose, &tt.pose, x, p, margin, clear_a,
                    );
                    if p == p0 {
                        probes[b] = probe;
                    }
                    p = q;
                }
                let mut d = [f32::INFINITY; MAX_COLLIDERS];
                let mut n = [Vec3::ZERO; MAX_COLLIDERS];
                for (b, c) in to.iter().enumerate() {
                    (d[b], n[b]) = if p == p0 {
                        c.distance_probed(p, far, probes[b])
                    } else {
                        c.distance(p, far)
                    };
                }
                (p, (d, n))
            })
            .unzip();

        let nb = Neighbors::build(&xp, h);
        let start = xp.clone();
        let (kernel, wall, vol, eps) = (&self.kernel, &self.wall, self.volume, self.epsilon);
        let w0 = kernel.value(0.0) * vol;
        let mut iterations = 0u32;
        let mut compression;
        // Kernel gradients of every neighbour pair, shared by the two passes of an iteration.
        // (SIMD-width vectors for the pair loops.)
        let PairBuffers {
            mut grads,
            mut weights,
        } = std::mem::take(&mut self.pairs);
        grads.resize(nb.indices.len(), Vec3A::ZERO);
        // And `V W` of every pair, which the XSPH smoothing reuses from the last iteration.
        weights.resize(nb.indices.len(), 0.0);
        let omega = cfg.over_relaxation;
        let mut dens: Vec<Density>;
        loop {
            let xa: Vec<Vec3A> = xp
                .par_iter()
                .with_min_len(CHUNK)
                .map(|&p| p.into())
                .collect();
            dens = split_mut(&mut grads, &nb.offsets)
                .into_par_iter()
                .zip(split_mut(&mut weights, &nb.offsets))
                .with_min_len(CHUNK)
                .enumerate()
                .map(|(i, (gs, ws))| {
                    let p = xp[i];
                    let (mut rho, mut grad, mut sq) =
                        density_sums(kernel, vol, w0, &xa, i, nb.of(i), gs, ws);
                    let moved = (p - start[i]).length();
                    let mut wall_gradient = Vec3::ZERO;
                    let mut dist = [f32::INFINITY; MAX_COLLIDERS];
                    let (d0, n0) = &start_dist[i];
                    for (b, c) in to.iter().enumerate() {
                        let lower = d0[b] - moved;
                        dist[b] = lower;
                        if lower >= far {
                            continue;
                        }
                        let (d, n) = first_order_distance(c, p, start[i], d0[b], n0[b], far);
                        let (phi, dphi) = wall.eval(d);
                        rho += phi;
                        wall_gradient += n * dphi;
                    }
                    grad += Vec3A::from(wall_gradient);
                    sq += grad.length_squared();
                    let compression = (rho - 1.0).max(0.0);
                    Density {
                        lambda: -compression / (sq + eps),
                        compression,
                        wall_gradient,
                        dist,
                    }
                })
                .collect();
            compression =
                dens.iter().map(|d| d.compression as f64).sum::<f64>() / xp.len().max(1) as f64;
            if (iterations >= cfg.min_iterations && compression < cfg.density_tolerance as f64)
                || iterations >= cfg.max_iterations
            {
                break;
            }
            iterations += 1;
            let lambda: Vec<f32> = dens
                .par_iter()
                .with_min_len(CHUNK)
                .map(|d| d.lambda * omega)
                .collect();
            xp = (0..xp.len())
                .into_par_iter()
                .with_min_len(CHUNK)
                .map(|i| {
                    let p = xp[i];
                    let li = lambda[i];
                    let mut dp = Vec3A::from(dens[i].wall_gradient * li);
                    let o = nb.offsets[i] as usize;
                    for (k, &j) in nb.of(i).iter().enumerate() {
                        dp += grads[o + k] * (li + lambda[j as usize]);
                    }
                    let dp = Vec3::from(dp);
                    let step = dp.length();
                    let mut q = p + dp;
                    for (b, c) in to.iter().enumerate() {
                        if dens[i].dist[b] - step < margin {
                            q = resolve(c.shape, &c.bounds, &c.pose, &c.pose, p, q, margin);
                        }
                    }
                    q
                })
                .collect();
        }

        // Velocities from positions, then XSPH smoothing.
        let inv_dt = 1.0 / dt;
        let v_new: Vec<Vec3> = xp
            .par_iter()
            .zip(&self.x)
            .map(|(p, x)| (*p - *x) * inv_dt)
            .collect();
        // Surface tension, refreshed once per capillary time (the period of the shortest
        // capillary wave the particles resolve; `stable_dt` keeps the substep below it): every
        // third substep at 2.4 mm and 1/480 s. Between refreshes each particle keeps its own
        // acceleration. Measured on the drop of `liquids validate droplet`: refreshing every
        // substep shortens the period by 0.3 % (default) and 0.2 % (quick) of Rayleigh's; at
        // twice the capillary time it is as accurate, at three times the quick drop's swing
        // grows (energy is injected) and at four the default drop sheds particles.
        if let Some(csf) = &self.tension {
            if self.tension_acc.len() != xp.len()
                || self.tension_age + 0.5 * dt64 >= self.capillary_time() as f64
            {
                self.tension_acc = csf.accelerations(&xp);
                self.tension_age = 0.0;
            }
            self.tension_age += dt64;
        }
        let cfg = &self.cfg;
        // The iterations stop right after evaluating the density at `xp`, so `dens` holds the
        // final positions' gradients and distance bounds.
        let tension = self.tension.as_ref().map(|_| &self.tension_acc);
        let adhesion = self.adhesion.as_ref();
        let xsph = cfg.xsph;
        let v_smooth: Vec<Vec3> = (0..xp.len())
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|i| {
                let mut acc = Vec3::ZERO;
                let o = nb.offsets[i] as usize;
                for (k, &j) in nb.of(i).iter().enumerate() {
                    acc += (v_new[j as usize] - v_new[i]) * weights[o + k];
                }
                let mut force = tension.map_or(Vec3::ZERO, |a| a[i]);
                if let Some(sf) = adhesion {
                    let p = xp[i];
                    let (d0, n0) = &start_dist[i];
                    for (b, c) in to.iter().enumerate() {
                        if dens[i].dist[b] >= sf.h {
                            continue;
                        }
                        let (d, n) = first_order_distance(c, p, start[i], d0[b], n0[b], far);
                        force -= n * sf.wall(d);
                    }
                }
                let v = v_new[i] + acc * xsph;
                if tension.is_some() || adhesion.is_some() {
                    v + force * dt
                } else {
                    v
                }
            })
            .collect();

        // Wall friction and the leak check, at the final positions.
        let contact = cfg.spacing;
        let friction = cfg.wall_friction;
        let walls: Vec<(Vec3, u64, [f32; MAX_COLLIDERS])> = (0..xp.len())
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|i| {
                let p = xp[i];
                let mut v = v_smooth[i];
                let mut inside = 0u64;
                let moved = (p - start[i]).length();
                let lower = start_dist[i].0.map(|d| d - moved);
                for (b, (f, c)) in from.iter().zip(&to).enumerate() {
                    // The rigorous bound (as in the iterations) clears most particles without
                    // evaluating the solid; 1 um covers the bound's own round-off.
                    if start_dist[i].0[b] - moved > contact + 1e-6 {
                        continue;
                    }
                    let (d, n) = c.distance(p, contact);
                    if d < 0.0 {
                        inside |= 1 << b;
                    }
                    if d < contact && friction * c.friction > 0.0 && n != Vec3::ZERO {
                        // Velocity of the wall at p, from its motion over the substep.
                        let local = c.pose.inverse_apply(p);
                        let vw = (p - f.pose.apply(local)) * inv_dt;
                        let rel = v - vw;
                        let normal = n * rel.dot(n);
                        let tangential = rel - normal;
                        let damp = 1.0
                            / (1.0
                                + dt * friction * c.friction * tangential.length() / cfg.spacing);
                        v = vw + normal + tangential * damp;
                    }
                }
                (v, inside, lower)
            })
            .collect();

        // The largest speed (max is exact in any order; a non-finite one counts as infinite).
        let vmax = walls
            .par_iter()
            .with_min_len(CHUNK)
            .map(|(v, _, _)| {
                let s = v.length();
                if s.is_finite() {
                    s
                } else {
                    f32::INFINITY
                }
            })
            .reduce(|| 0.0f32, f32::max);
        if !vmax.is_finite() {
            return Err(Error::BlowUp {
                time_s: t + dt64,
                speed: f64::NAN,
            });
        }
        if vmax > cfg.max_speed {
            return Err(Error::BlowUp {
                time_s: t + dt64,
                speed: vmax as f64,
            });
        }
        self.v = walls.par_iter().with_min_len(CHUNK).map(|w| w.0).collect();
        self.clearance = Some(Clearance {
            x: xp.clone(),
            poses: to.iter().map(|c| c.pose).collect(),
            lower: walls.par_iter().with_min_len(CHUNK).map(|w| w.2).collect(),
        });
        self.x = xp;
        self.pairs = PairBuffers { grads, weights };

        if let Some(st) = stats {
            st.substeps += 1;
            st.iterations += iterations as u64;
            st.density_error_sum += compression;
            st.density_error_max = st.density_error_max.max(compression);
            st.max_speed = st.max_speed.max(vmax as f64);
            if st.wall_violations.len() != colliders.len() {
                st.wall_violations = vec![0; colliders.len()];
            }
            if st.ever_inside.len() != self.x.len() {
                st.ever_inside = vec![false; self.x.len()];
            }
            for (i, (_, bits, _)) in walls.iter().enumerate() {
                if *bits != 0 {
                    st.ever_inside[i] = true;
                    for (b, w) in st.wall_violations.iter_mut().enumerate() {
                        if bits & (1 << b) != 0 {
                            *w += 1;
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// Mean and largest compression `max(rho/rho_0 - 1, 0)` of the current state.
    pub fn compression(&self, colliders: &[Collider], t: f64) -> (f64, f64) {
        let h = self.kernel.support();
        let nb = Neighbors::build(&self.x, h);
        let to: Vec<Placed> = colliders.iter().map(|c| Placed::at(c, t)).collect();
        let c: Vec<f32> = (0..self.x.len())
            .into_par_iter()
            .map(|i| {
                let p = self.x[i];
                let mut rho = self.volume * self.kernel.value(0.0);
                for &j in nb.of(i) {
                    rho += self.volume * self.kernel.value((p - self.x[j as usize]).length());
                }
                for c in &to {
                    rho += self.wall.eval(c.distance(p, h).0).0;
                }
                (rho - 1.0).max(0.0)
            })
            .collect();
        let mean = c.iter().map(|&x| x as f64).sum::<f64>() / c.len().max(1) as f64;
        (mean, c.iter().copied().fold(0.0f32, f32::max) as f64)
    }
}

/// Particle `i`'s sums over its neighbours `js`: the density `w0 + V sum W`, the constraint
/// gradient `sum V grad W` and the sum of its terms' squared lengths, with each pair's
/// `V grad W` (1/m) written to `gs` and its `V W` to `ws`. `xa` holds the positions (m).
///
/// Pair by pair in list order, with glam's operations (distances `sqrt((x^2 + y^2) + z^2)`).
/// On x86-64, [`density_sums_sse`] gives the same bytes four pairs at a time.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline]
#[allow(clippy::too_many_arguments)]
fn density_sums_scalar(
    kernel: &CubicSpline,
    vol: f32,
    w0: f32,
    xa: &[Vec3A],
    i: usize,
    js: &[u32],
    gs: &mut [Vec3A],
    ws: &mut [f32],
) -> (f32, Vec3A, f32) {
    let (mut rho, mut grad, mut sq) = (w0, Vec3A::ZERO, 0.0f32);
    let pa = xa[i];
    for ((&j, gw), ww) in js.iter().zip(gs.iter_mut()).zip(ws.iter_mut()) {
        let r = pa - xa[j as usize];
        let d = r.length();
        *ww = vol * kernel.value(d);
        rho += *ww;
        *gw = r * (vol * kernel.derivative(d) / d.max(1e-9));
        grad += *gw;
        sq += gw.length_squared();
    }
    (rho, grad, sq)
}

/// [`density_sums_scalar`], with the distances, the kernel and the gradients of four pairs at
/// a time in SSE lanes (the same IEEE operations in the same order, lane by lane); the sums
/// still run pair by pair in list order, so the bytes are the scalar loop's on any machine and
/// thread count. Hand-written: this loop was 40 % of a default-preset pour's time one pair at
/// a time (measured with `perf`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
#[allow(clippy::too_many_arguments)]
fn density_sums_sse(
    kernel: &CubicSpline,
    vol: f32,
    w0: f32,
    xa: &[Vec3A],
    i: usize,
    js: &[u32],
    gs: &mut [Vec3A],
    ws: &mut [f32],
) -> (f32, Vec3A, f32) {
    use std::arch::x86_64::*;
    let (mut rho, mut grad, mut sq) = (w0, Vec3A::ZERO, 0.0f32);
    let pa = xa[i];
    let vol4 = _mm_set1_ps(vol);
    let tiny = _mm_set1_ps(1e-9);
    for ((cj, cg), cw) in js.chunks(4).zip(gs.chunks_mut(4)).zip(ws.chunks_mut(4)) {
        // Rows p_i - p_j (lanes past the list: zero), transposed to x, y, z columns.
        let mut rows = [_mm_setzero_ps(); 4];
        for (row, &j) in rows.iter_mut().zip(cj) {
            *row = (pa - xa[j as usize]).into();
        }
        let [rx, ry, rz, _] = transpose(rows);
        let d2 = _mm_add_ps(
            _mm_add_ps(_mm_mul_ps(rx, rx), _mm_mul_ps(ry, ry)),
            _mm_mul_ps(rz, rz),
        );
        let d = _mm_sqrt_ps(d2);
        let (w, dw) = kernel.value_and_derivative_x4(d);
        let w = glam::Vec4::from(_mm_mul_ps(vol4, w)).to_array();
        let s = _mm_div_ps(_mm_mul_ps(vol4, dw), _mm_max_ps(d, tiny));
        let (gx, gy, gz) = (_mm_mul_ps(rx, s), _mm_mul_ps(ry, s), _mm_mul_ps(rz, s));
        let g2 = _mm_add_ps(
            _mm_add_ps(_mm_mul_ps(gx, gx), _mm_mul_ps(gy, gy)),
            _mm_mul_ps(gz, gz),
        );
        let g2l = glam::Vec4::from(g2).to_array();
        // Back to one row per pair: (gx, gy, gz, |g|^2); Vec3A ignores the fourth lane.
        let g = transpose([gx, gy, gz, g2]);
        for (l, (gw, ww)) in cg.iter_mut().zip(cw.iter_mut()).enumerate() {
            *ww = w[l];
            rho += w[l];
            *gw = Vec3A::from(g[l]);
            grad += *gw;
            sq += g2l[l];
        }
    }
    (rho, grad, sq)
}

/// The 4x4 transpose of four SSE rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
#[inline]
fn transpose([a, b, c, d]: [std::arch::x86_64::__m128; 4]) -> [std::arch::x86_64::__m128; 4] {
    use std::arch::x86_64::*;
    let ab_lo = _mm_unpacklo_ps(a, b);
    let cd_lo = _mm_unpacklo_ps(c, d);
    let ab_hi = _mm_unpackhi_ps(a, b);
    let cd_hi = _mm_unpackhi_ps(c, d);
    [
        _mm_movelh_ps(ab_lo, cd_lo),
        _mm_movehl_ps(cd_lo, ab_lo),
        _mm_movelh_ps(ab_hi, cd_hi),
        _mm_movehl_ps(cd_hi, ab_hi),
    ]
}

/// The pair sums, four pairs at a time where the machine is x86-64.
#[inline]
#[allow(clippy::too_many_arguments)]
fn density_sums(
    kernel: &CubicSpline,
    vol: f32,
    w0: f32,
    xa: &[Vec3A],
    i: usize,
    js: &[u32],
    gs: &mut [Vec3A],
    ws: &mut [f32],
) -> (f32, Vec3A, f32) {
    // SAFETY: SSE2 is part of the x86-64 baseline: every x86-64 CPU has it.
    #[cfg(target_arch = "x86_64")]
    unsafe {
        density_sums_sse(kernel, vol, w0, xa, i, js, gs, ws)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        density_sums_scalar(kernel, vol, w0, xa, i, js, gs, ws)
    }
}

/// Distance and normal of solid `c` at `p` (m): to first order from those at the iterations'
/// start (`d0`, `n0` at `p0`), which hold within a substep since displacements are a small
/// fraction of a spacing; evaluated afresh within `far` where the start had no normal.
#[inline]
fn first_order_distance(c: &Placed, p: Vec3, p0: Vec3, d0: f32, n0: Vec3, far: f32) -> (f32, Vec3) {
    if n0 == Vec3::ZERO {
        c.distance(p, far)
    } else {
        (d0 + n0.dot(p - p0), n0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use liquids_scene::{Pose, Tank};
    use std::sync::Arc;

    fn block(n: [usize; 3], s: f32, origin: Vec3) -> Vec<Vec3> {
        let mut v = Vec::new();
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    v.push(origin + (Vec3::new(i as f32, j as f32, k as f32) + 0.5) * s);
                }
            }
        }
        v
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn four_pair_density_sums_are_bitwise_the_scalar_ones() {
        // A jittered lattice, so that distances fall everywhere in the support and lists have
        // every length modulo 4.
        let s = 0.0024f32;
        let kernel = CubicSpline::new(2.0 * s);
        let mut seed = 7u64;
        let mut jitter = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.6 * s
        };
        let pts: Vec<Vec3> = block([9, 8, 7], s, Vec3::ZERO)
            .into_iter()
            .map(|p| p + Vec3::new(jitter(), jitter(), jitter()))
            .collect();
        let xa: Vec<Vec3A> = pts.iter().map(|&p| p.into()).collect();
        let nb = Neighbors::build(&pts, kernel.support());
        let (vol, w0) = (s * s * s, kernel.value(0.0) * s * s * s);
        for i in 0..pts.len() {
            let js = nb.of(i);
            let (mut ga, mut gb) = (vec![Vec3A::ZERO; js.len()], vec![Vec3A::ZERO; js.len()]);
            let (mut wa, mut wb) = (vec![0.0f32; js.len()], vec![0.0f32; js.len()]);
            let a = density_sums_scalar(&kernel, vol, w0, &xa, i, js, &mut ga, &mut wa);
            // SAFETY: SSE2 is part of the x86-64 baseline.
            let b = unsafe { density_sums_sse(&kernel, vol, w0, &xa, i, js, &mut gb, &mut wb) };
            let bits = |w: &[f32]| w.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&wa), bits(&wb), "pair weights of {i}");
            assert_eq!(a.0.to_bits(), b.0.to_bits(), "density of {i}");
            assert_eq!(
                Vec3::from(a.1).to_array().map(f32::to_bits),
                Vec3::from(b.1).to_array().map(f32::to_bits)
            );
            assert_eq!(a.2.to_bits(), b.2.to_bits(), "squared gradients of {i}");
            for (x, y) in ga.iter().zip(&gb) {
                assert_eq!(
                    Vec3::from(*x).to_array().map(f32::to_bits),
                    Vec3::from(*y).to_array().map(f32::to_bits)
                );
            }
        }
    }

    #[test]
    fn rest_lattice_has_rest_density() {
        let cfg = SolverConfig {
            spacing: 0.01,
            ..Default::default()
        };
        let f = Fluid::new(block([12, 12, 12], 0.01, Vec3::ZERO), cfg).unwrap();
        let (mean, max) = f.compression(&[], 0.0);
        // Interior particles sit exactly at rest density; none is compressed.
        assert!(mean < 1e-5 && max < 1e-4, "{mean} {max}");
    }

    #[test]
    fn liquid_at_rest_in_a_tank_stays_in_and_incompressible() {
        let s = 0.005;
        let cfg = SolverConfig {
            spacing: s,
            ..Default::default()
        };
        let tank = Tank {
            size: Vec3::new(0.06, 0.04, 0.1),
            thickness: 0.004,
        };
        let col = vec![Collider::fixed("tank", Arc::new(tank), Pose::IDENTITY)];
        let mut f = Fluid::new(block([12, 8, 8], s, Vec3::ZERO), cfg).unwrap();
        let mut st = SolverStats::default();
        for k in 0..30 {
            f.advance(&col, k as f64 / 60.0, (k + 1) as f64 / 60.0, Some(&mut st))
                .unwrap();
        }
        assert_eq!(st.wall_violations, vec![0]);
        assert!(
            st.density_error_mean() < 0.01,
            "{}",
            st.density_error_mean()
        );
        let top = f.x.iter().map(|p| p.z).fold(0.0f32, f32::max);
        assert!(top < 0.045 && top > 0.03, "surface at {top}");
        assert!(st.max_speed < 0.5, "{}", st.max_speed);
    }
}
