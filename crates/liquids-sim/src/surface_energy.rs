//! Surface tension as the gradient of a surface energy measured by the particles' missing
//! neighbours.
//!
//! A particle inside the liquid has a full neighbourhood: its colour (its kernel sum of the
//! liquid, `c_i = V sum_j W_ij` over itself and its neighbours) is 1, the rest density. A
//! particle on the surface lacks the neighbours beyond it, and its deficiency `1 - c_i` is the
//! share of it that is exposed. The liquid's surface energy is taken as
//! `E = e_0 sum_i (1 - c_i)`, `e_0` chosen so that a flat free surface of the rest lattice the
//! density constraint keeps costs exactly `sigma` per unit area:
//! `e_0 = sigma s^2 / D`, `D = sum_k (1 - c_k)` over the layers `k` of that lattice.
//!
//! The force is `-grad E`: since `W_ij` appears in `c_i` and in `c_j`,
//! `a_i = (2 e_0 / m) sum_j V grad_i W_ij = -(2 sigma / (rho_0 s D)) N_i`, with `m = rho_0 s^3`
//! and `N_i = -V sum_j grad_i W_ij` the particle's outward colour gradient: a pull toward denser
//! liquid, zero inside the liquid where the neighbourhood is balanced.
//!
//! Why this energy:
//! - It is conservative, and the density constraint bounds what it can release: inside the
//!   liquid `c` is already 1 and the constraint allows no more, so the only energy it can give
//!   up is the surface's own (a drop becoming round, a sheet closing), as in real liquid.
//! - A dispersed particle has the largest deficiency, so spray costs energy. (An energy that
//!   measures area by the colour gradient `|grad c|` instead, tried first, vanishes on a
//!   particle with no neighbours: minimising it blew a drop apart.)
//! - It is free: `N_i` is the sum of kernel gradients the density projection has just
//!   computed.
//!
//! Two other methods were built and measured first (ARCHITECTURE.md has the figures):
//! - Akinci et al. 2013's cohesion, a pair force strongest at half its support, which is the
//!   rest spacing here: with the position-based density constraint a drop froze into a solid
//!   at a quarter of the default substep and heated up and boiled apart at the default;
//! - a continuum surface force (Brackbill et al. 1992; Morris 2000), `-sigma kappa N`: its
//!   curvature from a particle surface is noisy (10-90 % range 27-245 /m on a 20-mm drop whose
//!   true curvature is about 100 /m), and, not derived from an energy, the noise heated the drop
//!   (rms particle speed 0.07 m/s against the oscillation's 0.02) and drove particles off it.

use glam::Vec3;

use crate::kernel::CubicSpline;

/// The surface-energy force for one resolution.
#[derive(Clone, Debug)]
pub struct SurfaceEnergy {
    /// `2 e_0 / m = 2 sigma / (rho_0 s D)` (m^2/s^2): times `sum_j V grad W` (1/m) gives m/s^2.
    coef: f32,
    /// `D` (dimensionless): the summed deficiency of a flat surface's layers.
    pub deficiency: f32,
}

impl SurfaceEnergy {
    /// The force for surface tension `sigma` (N/m), rest density `rho0` (kg/m^3), particle
    /// `spacing` (m), `kernel` and kernel `volume` (m^3).
    pub fn new(
        sigma: f64,
        rho0: f64,
        spacing: f32,
        kernel: &CubicSpline,
        volume: f32,
    ) -> SurfaceEnergy {
        let deficiency = flat_surface_deficiency(kernel, spacing, volume);
        SurfaceEnergy {
            coef: (2.0 * sigma / (rho0 * spacing as f64 * deficiency as f64)) as f32,
            deficiency,
        }
    }

    /// The acceleration (m/s^2) of a particle whose kernel gradients sum to `g`
    /// (`V sum_j grad_i W_ij`, 1/m; minus its outward colour gradient).
    #[inline]
    pub fn acceleration(&self, g: Vec3) -> Vec3 {
        g * self.coef
    }

    /// The energy `e_0 (1 - c)` (J) of a particle of colour `c`, for tests and diagnostics;
    /// `spacing` (m) and `sigma` (N/m) as given to [`SurfaceEnergy::new`].
    pub fn energy(&self, sigma: f64, spacing: f32, c: f64) -> f64 {
        sigma * (spacing as f64).powi(2) / self.deficiency as f64 * (1.0 - c)
    }
}

/// `D = sum_k (1 - c_k)` over the layers of a rest lattice below a flat free surface.
fn flat_surface_deficiency(kernel: &CubicSpline, s: f32, volume: f32) -> f32 {
    let h = kernel.support() as f64;
    let s = s as f64;
    let reach = (h / s).ceil() as i32 + 1;
    let mut d = 0.0f64;
    for layer in 0..=reach {
        // A particle `layer` spacings below the first layer: the lattice's layers reach from
        // `layer` above it (the first) down without end.
        let mut c = 0.0f64;
        for k in -layer..=reach {
            for a in -reach..=reach {
                for b in -reach..=reach {
                    let r = (((a * a + b * b + k * k) as f64) * s * s).sqrt();
                    c += volume as f64 * kernel.value(r as f32) as f64;
                }
            }
        }
        d += 1.0 - c;
    }
    d as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn colour(k: &CubicSpline, v: f32, x: &[Vec3], i: usize) -> f64 {
        x.iter()
            .map(|q| (v * k.value((x[i] - *q).length())) as f64)
            .sum()
    }

    #[test]
    fn the_force_is_minus_the_gradient_of_the_surface_energy() {
        let s = 0.0024f32;
        let k = CubicSpline::new(2.0 * s);
        let v = s * s * s;
        let sigma = 0.0728;
        let se = SurfaceEnergy::new(sigma, 1000.0, s, &k, v);
        let mut x = Vec::new();
        for n in 0..64 {
            let (i, j, l) = (n % 4, (n / 4) % 4, n / 16);
            let jitter = Vec3::new(
                (n as f32 * 0.7).sin(),
                (n as f32 * 1.3).cos(),
                (n as f32 * 2.1).sin(),
            );
            x.push(Vec3::new(i as f32, j as f32, l as f32) * s + jitter * (0.1 * s));
        }
        let energy = |x: &[Vec3]| -> f64 {
            (0..x.len())
                .map(|i| se.energy(sigma, s, colour(&k, v, x, i)))
                .sum()
        };
        let m = 1000.0 * (s as f64).powi(3);
        for i in [0usize, 5, 21, 42] {
            let mut g = Vec3::ZERO;
            for q in &x {
                let r = x[i] - *q;
                let d = r.length();
                if d > 0.0 && d < k.support() {
                    g += r * (v * k.derivative(d) / d);
                }
            }
            let a = se.acceleration(g);
            for axis in 0..3 {
                let h = 2e-5f32;
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[i][axis] += h;
                xm[i][axis] -= h;
                let fd = -(energy(&xp) - energy(&xm)) / (2.0 * h as f64) / m;
                let got = a[axis] as f64;
                assert!(
                    (fd - got).abs() < 0.02 * fd.abs().max(0.05),
                    "{i} {axis}: {fd} {got}"
                );
            }
        }
    }

    #[test]
    fn a_flat_surface_costs_sigma_per_area_and_the_inside_nothing() {
        let s = 0.0024f32;
        let k = CubicSpline::new(2.0 * s);
        // The kernel volume that makes the rest lattice's colour 1 (as the solver's).
        let mut sum = 0.0f64;
        for a in -3i32..=3 {
            for b in -3i32..=3 {
                for c in -3i32..=3 {
                    sum += k.value((((a * a + b * b + c * c) as f32).sqrt()) * s) as f64;
                }
            }
        }
        let v = (1.0 / sum) as f32;
        let se = SurfaceEnergy::new(0.0728, 1000.0, s, &k, v);
        // The first layer lacks a good part of its neighbourhood; the fourth none.
        assert!(
            se.deficiency > 0.05 && se.deficiency < 1.0,
            "{}",
            se.deficiency
        );
        assert_eq!(se.energy(0.0728, s, 1.0), 0.0);
        // A column of the flat surface: sum of its layers' energies / s^2 = sigma.
        let e0 = se.energy(0.0728, s, 0.0);
        assert!((e0 * se.deficiency as f64 / (s as f64).powi(2) - 0.0728).abs() < 1e-9);
    }
}
