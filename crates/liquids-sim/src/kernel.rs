//! SPH kernel and the boundary's kernel-volume fraction.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// The cubic spline kernel (Monaghan 1992) with compact support radius `h` (metres), normalised
/// so that its integral over space is 1 (units 1/m^3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CubicSpline {
    h: f32,
    inv_h: f32,
    sigma: f32,
}

impl CubicSpline {
    /// A kernel of support radius `h` (m).
    pub fn new(h: f32) -> Self {
        CubicSpline {
            h,
            inv_h: 1.0 / h,
            sigma: 8.0 / (std::f32::consts::PI * h * h * h),
        }
    }

    /// Support radius (m).
    pub fn support(&self) -> f32 {
        self.h
    }

    /// `W(r)` (1/m^3) at distance `r` (m). Branch-free: `sigma (2 (1-q)^3_+ - 8 (1/2-q)^3_+)`.
    #[inline]
    pub fn value(&self, r: f32) -> f32 {
        let q = r * self.inv_h;
        let a = (1.0 - q).max(0.0);
        let b = (0.5 - q).max(0.0);
        self.sigma * (2.0 * a * a * a - 8.0 * b * b * b)
    }

    /// `dW/dr` (1/m^4) at distance `r` (m).
    #[inline]
    pub fn derivative(&self, r: f32) -> f32 {
        let q = r * self.inv_h;
        let a = (1.0 - q).max(0.0);
        let b = (0.5 - q).max(0.0);
        self.sigma * self.inv_h * (24.0 * b * b - 6.0 * a * a)
    }

    /// `W(r)` (1/m^3) and `dW/dr` (1/m^4) at four distances `r` (m) at once: lane for lane
    /// the same IEEE operations, in the same order, as [`value`](Self::value) and
    /// [`derivative`](Self::derivative), so each lane is bitwise their result. Hand-written
    /// SSE (the x86-64 baseline, so every x86-64 machine runs it) because the solver's
    /// neighbour-pair loop, where this is evaluated, took 40 % of a default-preset pour's time
    /// one pair at a time (measured with `perf`).
    ///
    /// # Safety
    /// The CPU must have SSE2, as every x86-64 CPU does.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "sse2")]
    #[inline]
    pub fn value_and_derivative_x4(&self, r: __m128) -> (__m128, __m128) {
        let zero = _mm_setzero_ps();
        let q = _mm_mul_ps(r, _mm_set1_ps(self.inv_h));
        let a = _mm_max_ps(_mm_sub_ps(_mm_set1_ps(1.0), q), zero);
        let b = _mm_max_ps(_mm_sub_ps(_mm_set1_ps(0.5), q), zero);
        let cube = |k: f32, x: __m128| _mm_mul_ps(_mm_mul_ps(_mm_mul_ps(_mm_set1_ps(k), x), x), x);
        let square = |k: f32, x: __m128| _mm_mul_ps(_mm_mul_ps(_mm_set1_ps(k), x), x);
        let value = _mm_mul_ps(
            _mm_set1_ps(self.sigma),
            _mm_sub_ps(cube(2.0, a), cube(8.0, b)),
        );
        let derivative = _mm_mul_ps(
            _mm_set1_ps(self.sigma * self.inv_h),
            _mm_sub_ps(square(24.0, b), square(6.0, a)),
        );
        (value, derivative)
    }

    /// `d^2W/dr^2` (1/m^5) at distance `r` (m).
    #[inline]
    pub fn second_derivative(&self, r: f32) -> f32 {
        let q = r * self.inv_h;
        let a = (1.0 - q).max(0.0);
        let b = (0.5 - q).max(0.0);
        self.sigma * self.inv_h * self.inv_h * (12.0 * a - 48.0 * b)
    }
}

/// The wall's share of a particle's density, as a function of the particle's distance to the
/// wall: the density that a rest lattice of particles continued behind a plane wall would add,
/// `phi(d) = V sum_{k >= 1} sum_{i,j} W(|(i s, j s, d + (k - 1/2) s)|)` with `V` the particle's
/// kernel volume and `s` the spacing. It stands in for the wall's missing neighbours (a planar
/// density map), and makes a rest lattice beside a flat wall (first layer at `d = s/2`) exactly
/// as dense as the liquid's interior; `phi(d >= h) = 0`.
#[derive(Clone, Debug)]
pub struct WallFraction {
    h: f32,
    step: f32,
    phi: Vec<f32>,
    dphi: Vec<f32>,
}

impl WallFraction {
    const N: usize = 2048;

    /// Tabulates `phi` on `[-h, h]` for `kernel`, particle `spacing` (m) and kernel `volume`
    /// (m^3).
    pub fn new(kernel: &CubicSpline, spacing: f32, volume: f32) -> Self {
        let h = kernel.support() as f64;
        let s = spacing as f64;
        let n = Self::N;
        let step = 2.0 * h / n as f64;
        let reach = (h / s).ceil() as i32 + 1;
        let (mut phi, mut dphi) = (Vec::with_capacity(n + 1), Vec::with_capacity(n + 1));
        for m in 0..=n {
            let d = -h + m as f64 * step;
            let (mut p, mut dp) = (0.0f64, 0.0f64);
            let mut k = 1;
            loop {
                let z = d + (k as f64 - 0.5) * s;
                if z >= h {
                    break;
                }
                for i in -reach..=reach {
                    for j in -reach..=reach {
                        let lat2 = (i * i + j * j) as f64 * s * s;
                        let r = (lat2 + z * z).sqrt();
                        if r < h {
                            p += kernel.value(r as f32) as f64;
                            if r > 0.0 {
                                dp += kernel.derivative(r as f32) as f64 * z / r;
                            }
                        }
                    }
                }
                k += 1;
            }
            phi.push((p * volume as f64) as f32);
            dphi.push((dp * volume as f64) as f32);
        }
        WallFraction {
            h: h as f32,
            step: step as f32,
            phi,
            dphi,
        }
    }

    /// `(phi(d), dphi/dd(d))` (dimensionless, 1/m) for distance `d` (m; negative inside the
    /// wall, where it is clamped at `-h`).
    #[inline]
    pub fn eval(&self, d: f32) -> (f32, f32) {
        if d >= self.h {
            return (0.0, 0.0);
        }
        let x = ((d + self.h) / self.step).max(0.0);
        let i = (x as usize).min(Self::N - 1);
        let f = x - i as f32;
        (
            self.phi[i] * (1.0 - f) + self.phi[i + 1] * f,
            self.dphi[i] * (1.0 - f) + self.dphi[i + 1] * f,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn four_lane_kernel_is_bitwise_the_scalar_one() {
        let k = CubicSpline::new(0.0048);
        // Distances across the support and past it, including both knots exactly.
        let mut rs: Vec<f32> = (0..4000).map(|i| i as f32 * 0.0048 / 3000.0).collect();
        rs.extend([0.0, 0.0024, 0.0048, 1e-12, 0.0023999999, 0.0048000001]);
        for c in rs.chunks_exact(4) {
            // SAFETY: SSE2 is part of the x86-64 baseline: every x86-64 CPU has it.
            let (v, d) = unsafe { k.value_and_derivative_x4(_mm_set_ps(c[3], c[2], c[1], c[0])) };
            let (v, d) = (
                glam::Vec4::from(v).to_array(),
                glam::Vec4::from(d).to_array(),
            );
            for (l, &r) in c.iter().enumerate() {
                assert_eq!(v[l].to_bits(), k.value(r).to_bits(), "W({r})");
                assert_eq!(d[l].to_bits(), k.derivative(r).to_bits(), "W'({r})");
            }
        }
    }

    #[test]
    fn second_derivative_matches_finite_difference() {
        let k = CubicSpline::new(0.01);
        for r in [0.001f32, 0.003, 0.0049, 0.0051, 0.007, 0.0099] {
            let e = 1e-6;
            let fd = (k.derivative(r + e) - k.derivative(r - e)) / (2.0 * e);
            let d2 = k.second_derivative(r);
            assert!((fd - d2).abs() < 2e-3 * d2.abs().max(1e7), "{r}: {fd} {d2}");
        }
    }

    #[test]
    fn kernel_integrates_to_one() {
        let k = CubicSpline::new(0.01);
        let n = 400;
        let dr = 0.01 / n as f64;
        let total: f64 = (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                4.0 * std::f64::consts::PI * r * r * k.value(r as f32) as f64 * dr
            })
            .sum();
        assert!((total - 1.0).abs() < 1e-4, "{total}");
    }

    #[test]
    fn kernel_derivative_matches_finite_difference() {
        let k = CubicSpline::new(0.02);
        for r in [0.001f32, 0.004, 0.009, 0.011, 0.015, 0.019] {
            let e = 1e-6;
            let fd = (k.value(r + e) - k.value(r - e)) / (2.0 * e);
            let d = k.derivative(r);
            assert!(
                (fd - d).abs() <= 2e-3 * d.abs().max(1.0),
                "r={r}: {fd} vs {d}"
            );
        }
        assert_eq!(k.value(0.02), 0.0);
        assert_eq!(k.derivative(0.021), 0.0);
    }

    #[test]
    fn wall_fraction_completes_a_rest_lattice_beside_a_wall() {
        let (sp, h) = (0.01f32, 0.02f32);
        let k = CubicSpline::new(h);
        // Kernel volume of a rest lattice.
        let mut sum = 0.0f64;
        for i in -3i32..=3 {
            for j in -3i32..=3 {
                for l in -3i32..=3 {
                    sum += k.value(sp * ((i * i + j * j + l * l) as f32).sqrt()) as f64;
                }
            }
        }
        let vol = (1.0 / sum) as f32;
        let w = WallFraction::new(&k, sp, vol);
        // The half of the lattice in front of the wall plus phi gives exactly 1, at the first
        // and second layer.
        for layer in 0..2 {
            let d = (layer as f32 + 0.5) * sp;
            let mut front = 0.0f64;
            for i in -3i32..=3 {
                for j in -3i32..=3 {
                    for l in -(layer as i32)..=3 {
                        front += k.value(sp * ((i * i + j * j + l * l) as f32).sqrt()) as f64;
                    }
                }
            }
            let total = front * vol as f64 + w.eval(d).0 as f64;
            assert!((total - 1.0).abs() < 1e-4, "layer {layer}: {total}");
        }
        assert_eq!(w.eval(h).0, 0.0);
        // Decreasing away from the wall; derivative matches a finite difference.
        assert!(w.eval(0.0).0 > w.eval(0.005).0);
        let e = 1e-5;
        let fd = (w.eval(0.007 + e).0 - w.eval(0.007 - e).0) / (2.0 * e);
        assert!(
            (fd - w.eval(0.007).1).abs() < 2e-2 * fd.abs(),
            "{fd} vs {}",
            w.eval(0.007).1
        );
    }
}
