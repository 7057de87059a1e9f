//! Dielectric optics: mirror reflection, Snell refraction and the exact Fresnel reflectance of
//! unpolarised light.

use glam::Vec3;

/// The mirror reflection of direction `d` about the unit normal `n`.
pub fn reflect(d: Vec3, n: Vec3) -> Vec3 {
    d - 2.0 * d.dot(n) * n
}

/// The refracted direction of unit `d` through a surface with unit normal `n` facing the
/// incoming side (`d . n < 0`), with `eta = n_incident / n_transmitted`; `None` at total
/// internal reflection.
pub fn refract(d: Vec3, n: Vec3, eta: f32) -> Option<Vec3> {
    let cos_i = -d.dot(n);
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i).max(0.0);
    if sin2_t >= 1.0 {
        return None;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    Some((eta * d + (eta * cos_i - cos_t) * n).normalize())
}

/// Fresnel reflectance of unpolarised light (the mean of the s and p reflectances) arriving at
/// `cos_i` (cosine of the angle to the normal, in `[0, 1]`) from a medium of index `n_i` onto
/// one of index `n_t`; 1 at total internal reflection.
pub fn fresnel(cos_i: f32, n_i: f32, n_t: f32) -> f32 {
    let cos_i = cos_i.clamp(0.0, 1.0);
    let eta = n_i / n_t;
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rs = (n_i * cos_i - n_t * cos_t) / (n_i * cos_i + n_t * cos_t);
    let rp = (n_t * cos_i - n_i * cos_t) / (n_t * cos_i + n_i * cos_t);
    0.5 * (rs * rs + rp * rp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fresnel_at_normal_incidence_is_the_textbook_value() {
        for n in [1.1f32, 1.2, 1.33, 1.5] {
            let want = ((n - 1.0) / (n + 1.0)).powi(2);
            assert!((fresnel(1.0, 1.0, n) - want).abs() < 1e-3, "{n}");
            // The same from inside.
            assert!((fresnel(1.0, n, 1.0) - want).abs() < 1e-3, "{n}");
        }
    }

    #[test]
    fn fresnel_tends_to_one_at_grazing_and_total_internal_reflection() {
        assert!(fresnel(1e-4, 1.0, 1.33) > 0.99);
        let r: Vec<f32> = (0..=90)
            .map(|k| fresnel((k as f32).to_radians().cos(), 1.0, 1.33))
            .collect();
        // Monotone in the angle from air.
        assert!(r.windows(2).all(|w| w[1] >= w[0] - 1e-6));
        // Beyond the critical angle inside water, everything is reflected.
        let critical = (1.0f32 / 1.33).asin();
        assert_eq!(fresnel((critical + 0.01).cos(), 1.33, 1.0), 1.0);
        assert!(fresnel((critical - 0.05).cos(), 1.33, 1.0) < 1.0);
    }

    #[test]
    fn refraction_obeys_snell_and_reflection_is_a_mirror() {
        let n = Vec3::Z;
        for deg in [0.0f32, 10.0, 30.0, 60.0, 85.0] {
            let a = deg.to_radians();
            let d = Vec3::new(a.sin(), 0.0, -a.cos());
            let t = refract(d, n, 1.0 / 1.33).unwrap();
            let sin_t = t.x.hypot(t.y);
            assert!((a.sin() - 1.33 * sin_t).abs() < 1e-5, "{deg}");
            assert!(t.z < 0.0);
            let r = reflect(d, n);
            assert!((r - Vec3::new(d.x, d.y, -d.z)).length() < 1e-6);
        }
        // From water at 60 degrees: total internal reflection.
        let a = 60f32.to_radians();
        assert!(refract(Vec3::new(a.sin(), 0.0, -a.cos()), n, 1.33).is_none());
    }
}
