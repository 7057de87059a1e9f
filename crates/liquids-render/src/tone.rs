//! Display values. The renderer works in display values (0 black, 1 white, written to 8-bit
//! PNG as they are); this module maps into them: the soft highlight shoulder that lit glaze
//! and HDR panoramas share, the sRGB transfer, and the exposure and tone curve that turn an
//! HDR panorama's linear radiance into display values.
//!
//! The tone curve of an HDR panorama pixel of linear radiance `L` at exposure `EV` is
//! `display = shoulder(srgb(2^EV * L))` per channel, where `srgb` is the sRGB transfer
//! function extended past 1 and `shoulder` is the identity up to 0.8 and then bends smoothly
//! towards 1 (slope 1 at the knee, so the curve is C1). So:
//! - mid-grey (18 % reflectance, exposed radiance 0.18) is display 0.461, as in sRGB;
//! - the exposure's white point, exposed radiance 1.0 (scene radiance `2^-EV`), is display
//!   [`WHITE_DISPLAY`] = 0.926;
//! - brighter radiance approaches 1 smoothly (in `f32` it reaches 1.0 only past about 20 times
//!   the white point; 8-bit 255 from about 3.7 times): the sun and bright sky keep their
//!   gradients instead of clipping flat white, in the panorama seen directly and in every
//!   reflection and refraction of it (which see the same display values, weighted by their
//!   Fresnel factors, so a reflection of the sun is a bright patch with its halo, not a flat
//!   white disc).
//!
//! Negative radiance (which a few EXR files hold from filtering) is treated as 0.

use glam::Vec3;

/// Where [`shoulder`] starts to bend (display value).
pub const KNEE: f32 = 0.8;

/// The display value of the exposure's white point (exposed radiance 1.0): `shoulder(1.0)`.
pub const WHITE_DISPLAY: f32 = 0.926_424_1;

/// The soft highlight shoulder of one value: identity up to [`KNEE`], then
/// `0.8 + 0.2 (1 - exp(-(x - 0.8) / 0.2))`, approaching 1.
pub fn shoulder1(x: f32) -> f32 {
    if x <= KNEE {
        x
    } else {
        // The literals as the renderer has always written them (0.2, not 1 - KNEE: same bytes).
        0.8 + 0.2 * (1.0 - (-(x - 0.8) / 0.2).exp())
    }
}

/// [`shoulder1`] per channel: lit surfaces do not clip flat.
pub fn shoulder(c: Vec3) -> Vec3 {
    Vec3::new(shoulder1(c.x), shoulder1(c.y), shoulder1(c.z))
}

/// The sRGB transfer function (linear to encoded), extended past 1 by the same power law;
/// 0 below 0.
pub fn srgb_encode(x: f32) -> f32 {
    if x <= 0.0 {
        0.0
    } else if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// The display value of linear radiance `l` at exposure `ev` (stops): the tone curve of the
/// module doc, monotonic in `l`, in `[0, 1]`.
pub fn tone_map(l: f32, ev: f32) -> f32 {
    shoulder1(srgb_encode(l * ev.exp2()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tone_curve_is_monotonic_and_below_one() {
        let mut prev = -1.0f32;
        let mut l = 0.0f32;
        while l < 1e5 {
            let d = tone_map(l, 0.0);
            assert!(d >= prev, "not monotonic at {l}: {d} < {prev}");
            assert!((0.0..=1.0).contains(&d), "{l} -> {d}");
            assert!(
                l > 16.0 || d < 1.0,
                "{l} -> {d}: flat white below 16x the white point"
            );
            prev = d;
            l = if l < 1e-3 { l + 1e-5 } else { l * 1.01 };
        }
        // Strictly increasing over the range a panorama uses (no flat clipping below the sun).
        for w in [0.01f32, 0.1, 1.0, 4.0, 16.0].windows(2) {
            assert!(tone_map(w[1], 0.0) > tone_map(w[0], 0.0) + 1e-3, "{w:?}");
        }
        assert_eq!(tone_map(-3.0, 0.0), 0.0);
    }

    #[test]
    fn exposure_maps_the_white_point_as_documented() {
        assert!((shoulder1(1.0) - WHITE_DISPLAY).abs() < 1e-6);
        // Exposed radiance 1 is the white point, whatever the exposure.
        for ev in [-3.0f32, -1.0, 0.0, 2.0] {
            let l = (-ev).exp2();
            assert!((tone_map(l, ev) - WHITE_DISPLAY).abs() < 1e-5, "ev {ev}");
            // One stop more light is one stop more exposure.
            assert!((tone_map(2.0 * l, ev) - tone_map(l, ev + 1.0)).abs() < 1e-6);
        }
        // Mid-grey is sRGB's 0.461, below the knee (unchanged by the shoulder).
        assert!((tone_map(0.18, 0.0) - 0.4613).abs() < 1e-3);
        // The shoulder is C1 at the knee.
        let e = 1e-3;
        let slope = (shoulder1(KNEE + e) - shoulder1(KNEE)) / e;
        assert!((slope - 1.0).abs() < 0.01, "{slope}");
    }
}
