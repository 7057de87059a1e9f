//! Adhesion to solids after Akinci, Akinci & Teschner, "Versatile Surface Tension and
//! Adhesion for SPH Fluids" (ACM TOG 32(6), 2013), the boundary term SPlisHSPlasH implements
//! in `SurfaceTension_Akinci2013`: a particle within the support `h` of a wall is drawn to it by
//! `beta rho_0 sum_k V A(|x_i - x_k|)` over a lattice of wall particles continued behind the
//! wall (as [`crate::kernel::WallFraction`] does for density), with Akinci's adhesion spline
//! `A` (non-zero between `h / 2` and `h`). The wall's own density term holds the particle off.
//!
//! # From the wetting to the coefficient
//! The paper leaves `beta` as an artist's control. Here it comes from the work of adhesion
//! `W_a = sigma (1 + cos theta)` (Young and Dupre; `theta` the contact angle): the adhesion is
//! the pair force of the potential `phi(r) = -beta rho_0 V m int_r^h A` between a liquid
//! particle (mass `m = rho_0 s^3`) and a wall particle (volume `V = s^3`), so separating a rest
//! lattice of liquid from the wall's lattice costs `W_a = beta rho_0^2 s^4 S_A` per unit area,
//! `S_A` the sum of `int_r^h A` over the pairs across the cut of one column of the lattice
//! (summed rather than integrated, since with a support of two spacings only four shells of
//! neighbours take part). So `beta = W_a / (rho_0^2 s^4 S_A)`.
//!
//! Akinci's cohesion term was tried beside it and left out (ARCHITECTURE.md, "Surface tension",
//! says why).

/// Akinci's adhesion spline `A(r)` (1/m^3) of support `h` (m):
/// `0.007 / h^3.25 (-4 r^2 / h + 6 r - 2 h)^(1/4)` for `h/2 < r <= h`, else 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdhesionSpline {
    h: f32,
}

impl AdhesionSpline {
    /// The spline of support `h` (m).
    pub fn new(h: f32) -> Self {
        AdhesionSpline { h }
    }

    /// `A(r)` (1/m^3).
    pub fn value(&self, r: f32) -> f32 {
        let h = self.h as f64;
        let r = r as f64;
        if r <= 0.5 * h || r > h {
            return 0.0;
        }
        let inner = (-4.0 * r * r / h + 6.0 * r - 2.0 * h).max(0.0);
        (0.007 / h.powf(3.25) * inner.powf(0.25)) as f32
    }
}

/// `sum over the pairs across a cut of a simple-cubic lattice of spacing s, per column, of
/// g(r)`: one column of particles above the plane (at heights `(k - 1/2) s`), every particle
/// below it (at `-(l - 1/2) s`, any lateral offset), `g` zero beyond `h`.
fn cut_sum(h: f64, s: f64, g: impl Fn(f64) -> f64) -> f64 {
    let reach = (h / s).ceil() as i32 + 1;
    let mut sum = 0.0;
    for k in 1..=reach {
        for l in 1..=reach {
            let z = (k + l - 1) as f64 * s;
            if z >= h {
                continue;
            }
            for a in -reach..=reach {
                for b in -reach..=reach {
                    let r = ((a * a + b * b) as f64 * s * s + z * z).sqrt();
                    if r < h {
                        sum += g(r);
                    }
                }
            }
        }
    }
    sum
}

/// `int_r^h f` by the midpoint rule (f in 1/m^3, result 1/m^2).
fn tail_integral(f: impl Fn(f32) -> f32, r: f64, h: f64) -> f64 {
    let n = 400;
    let dr = (h - r) / n as f64;
    (0..n)
        .map(|k| f((r + (k as f64 + 0.5) * dr) as f32) as f64 * dr)
        .sum()
}

/// The adhesion for one resolution, derived from the work of adhesion.
#[derive(Clone, Debug)]
pub struct Adhesion {
    /// Adhesion coefficient `beta` (m^4 / (kg s^2)).
    pub beta: f32,
    /// Support `h` (m).
    pub h: f32,
    step: f32,
    /// Adhesion acceleration toward a flat wall (m/s^2), tabulated over the distance to it on
    /// `[-h, h]`.
    wall: Vec<f32>,
}

impl Adhesion {
    const N: usize = 1024;

    /// The adhesion for work of adhesion `w_adhesion` (N/m), rest density `rho0` (kg/m^3),
    /// particle spacing `s` (m) and support `h` (m).
    pub fn new(w_adhesion: f64, rho0: f64, s: f32, h: f32) -> Self {
        let adhesion = AdhesionSpline::new(h);
        let (hd, sd) = (h as f64, s as f64);
        let s_a = cut_sum(hd, sd, |r| tail_integral(|t| adhesion.value(t), r, hd));
        let beta = w_adhesion / (rho0 * rho0 * sd.powi(4) * s_a);
        // Acceleration toward a wall at distance d: beta rho_0 V sum_k A(r_k) z_k / r_k over
        // the wall lattice at depths (k - 1/2) s behind the wall's surface.
        let n = Self::N;
        let step = 2.0 * hd / n as f64;
        let reach = (hd / sd).ceil() as i32 + 1;
        let wall = (0..=n)
            .map(|m| {
                let d = -hd + m as f64 * step;
                let mut acc = 0.0f64;
                for k in 1.. {
                    let z = d + (k as f64 - 0.5) * sd;
                    if z >= hd {
                        break;
                    }
                    for a in -reach..=reach {
                        for b in -reach..=reach {
                            let r = ((a * a + b * b) as f64 * sd * sd + z * z).sqrt();
                            if r > 0.0 && r < hd {
                                acc += adhesion.value(r as f32) as f64 * z / r;
                            }
                        }
                    }
                }
                (beta * rho0 * sd.powi(3) * acc) as f32
            })
            .collect();
        Adhesion {
            beta: beta as f32,
            h,
            step: step as f32,
            wall,
        }
    }

    /// The adhesion acceleration (m/s^2) toward a wall at distance `d` (m), as a magnitude.
    #[inline]
    pub fn wall(&self, d: f32) -> f32 {
        if d >= self.h {
            return 0.0;
        }
        let x = ((d + self.h) / self.step).max(0.0);
        let i = (x as usize).min(Self::N - 1);
        let f = x - i as f32;
        self.wall[i] * (1.0 - f) + self.wall[i + 1] * f
    }
}

/// The work of adhesion `sigma (1 + cos theta)` (N/m) of a liquid of surface tension `sigma`
/// (N/m) meeting a solid at contact angle `theta_deg` (degrees), by Young and Dupre.
pub fn work_of_adhesion(sigma: f64, theta_deg: f64) -> f64 {
    sigma * (1.0 + theta_deg.to_radians().cos())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_coefficient_reproduces_the_work_of_adhesion() {
        // Recompute the cut energy pair by pair from beta.
        let (s, h) = (0.0024f32, 0.0048f32);
        let a = Adhesion::new(0.136, 1000.0, s, h);
        let spline = AdhesionSpline::new(h);
        let s_a = cut_sum(h as f64, s as f64, |r| {
            tail_integral(|t| spline.value(t), r, h as f64)
        });
        let m = 1000.0 * (s as f64).powi(3);
        let energy = a.beta as f64 * 1000.0 * (s as f64).powi(3) * m * s_a / (s as f64).powi(2);
        assert!((energy / 0.136 - 1.0).abs() < 1e-4, "{energy}");
        // It pulls at one spacing from the wall, and not beyond the support.
        assert!(a.wall(0.5 * s) > 0.0);
        assert_eq!(a.wall(h), 0.0);
        assert_eq!(AdhesionSpline::new(h).value(0.4 * h), 0.0);
    }

    #[test]
    fn young_dupre_work_of_adhesion() {
        assert!((work_of_adhesion(0.07, 90.0) - 0.07).abs() < 1e-12);
        assert!((work_of_adhesion(0.07, 0.0) - 0.14).abs() < 1e-12);
    }
}
