//! Domain randomisation of the camera and the light, drawn per sequence: the camera moved,
//! turned and zoomed off its view's pose, the panorama turned about the vertical, and its
//! exposure varied. The grid's named values (48 views, 16 backgrounds, 8 panoramas) leave a
//! network few places to see a pour from and few lights to see it in; these draw from
//! continua around them. Each draw comes from a stream of its own (the dataset seed and the
//! sequence's number), after and apart from the grid's draws, so a dataset without
//! randomisation is the same bytes as before it existed, and switching one factor on leaves
//! every other variable of every sequence as it was.

use liquids_render::camera::{CameraJitter, MAX_JITTER_ANGLE_DEG, MAX_JITTER_OFFSET_M};
use liquids_render::trace::{Tint, TINT_DEPTH_M};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::seed::derive_seed;
use crate::Result;

/// What is randomised per sequence (all off by default: the grid's values alone).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomise {
    /// The camera's eye moved by up to this much along each world axis, uniformly (m; 0 off;
    /// at most [`MAX_JITTER_OFFSET_M`]).
    pub camera_offset_m: f32,
    /// The camera turned by up to this much in yaw and pitch, and half of it in roll,
    /// uniformly (degrees; 0 off; at most [`MAX_JITTER_ANGLE_DEG`]).
    pub camera_angle_deg: f32,
    /// The focal length scaled by a factor uniform in `[1 - r, 1 + r]` (unitless; 0 off; at
    /// most 0.5).
    pub focal_range: f32,
    /// The panorama (light, reflections, a photographic backdrop) turned about the vertical
    /// by an angle uniform in `[0, 2 pi)`.
    pub env_yaw: bool,
    /// An HDR panorama's exposure moved by up to this many stops from its default, uniformly
    /// (stops; 0 off; at most 3). 8-bit panoramas are used as they are.
    pub exposure_range_ev: f32,
    /// Share of the sequences whose liquid is coloured (tea, juice): its colour through 5 cm
    /// uniform in `[0.35, 1]` per channel (0 off, at most 1).
    pub tint_share: f32,
    /// A tinted liquid is also cloudy, scattering uniform in `[0, turbidity_max_per_m]` per
    /// metre (0: clear; at most 200).
    pub turbidity_max_per_m: f32,
}

/// One sequence's draw: what its render configuration gets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drawn {
    /// The camera's move, when the camera is randomised.
    pub camera: Option<CameraJitter>,
    /// The panorama's turn (radians), when it is randomised.
    pub env_yaw_rad: Option<f32>,
    /// The panorama's exposure (stops), when it is randomised.
    pub env_exposure_ev: Option<f32>,
    /// The liquid's tint, for the sequences drawn to have one.
    pub liquid_tint: Option<Tint>,
}

/// The stream of sequence `k`'s randomisation ("randomis" in ASCII), apart from the grid's.
const STREAM: u64 = 0x7261_6e64_6f6d_6973;

impl Randomise {
    /// True when nothing is randomised.
    pub fn is_off(&self) -> bool {
        *self == Randomise::default()
    }

    /// Checks every value, naming the field.
    pub fn validate(&self) -> Result<()> {
        crate::check_ranges(&[
            (
                "randomise.camera_offset_m",
                self.camera_offset_m,
                MAX_JITTER_OFFSET_M,
            ),
            (
                "randomise.camera_angle_deg",
                self.camera_angle_deg,
                MAX_JITTER_ANGLE_DEG,
            ),
            ("randomise.focal_range", self.focal_range, 0.5),
            ("randomise.exposure_range_ev", self.exposure_range_ev, 3.0),
            ("randomise.tint_share", self.tint_share, 1.0),
            (
                "randomise.turbidity_max_per_m",
                self.turbidity_max_per_m,
                200.0,
            ),
        ])
    }

    /// The draw of sequence `k` of a dataset seeded `seed`.
    pub fn draw(&self, seed: u64, k: u64) -> Drawn {
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed ^ STREAM, k));
        let mut sym = |a: f32| a * (2.0 * rng.random::<f32>() - 1.0);
        let moved =
            self.camera_offset_m > 0.0 || self.camera_angle_deg > 0.0 || self.focal_range > 0.0;
        // Every value is drawn whether or not its factor is on, so each factor's values do not
        // depend on which others are.
        let offset_m = [
            sym(self.camera_offset_m),
            sym(self.camera_offset_m),
            sym(self.camera_offset_m),
        ];
        let yaw_deg = sym(self.camera_angle_deg);
        let pitch_deg = sym(self.camera_angle_deg);
        let roll_deg = sym(0.5 * self.camera_angle_deg);
        let focal_scale = 1.0 + sym(self.focal_range);
        let yaw = std::f32::consts::TAU * rng.random::<f32>();
        let ev = liquids_render::background::DEFAULT_EXPOSURE_EV
            + self.exposure_range_ev * (2.0 * rng.random::<f32>() - 1.0);
        let tinted = rng.random::<f32>() < self.tint_share;
        let colour: [f32; 3] = std::array::from_fn(|_| 0.35 + 0.65 * rng.random::<f32>());
        let turbidity = self.turbidity_max_per_m * rng.random::<f32>();
        Drawn {
            camera: moved.then_some(CameraJitter {
                offset_m,
                yaw_deg,
                pitch_deg,
                roll_deg,
                focal_scale,
            }),
            env_yaw_rad: self.env_yaw.then_some(yaw),
            env_exposure_ev: (self.exposure_range_ev > 0.0).then_some(ev),
            liquid_tint: tinted.then(|| Tint {
                turbidity_per_m: turbidity,
                ..Tint::of_colour(colour, TINT_DEPTH_M)
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_stay_in_their_ranges_and_each_factor_draws_alike_whatever_the_others() {
        let all = Randomise {
            camera_offset_m: 0.05,
            camera_angle_deg: 8.0,
            focal_range: 0.2,
            env_yaw: true,
            exposure_range_ev: 1.0,
            tint_share: 0.5,
            turbidity_max_per_m: 20.0,
        };
        let tinted = (0..200)
            .filter(|&k| all.draw(7, k).liquid_tint.is_some())
            .count();
        assert!(
            (70..130).contains(&tinted),
            "{tinted} of 200 tinted at a share of 0.5"
        );
        all.validate().unwrap();
        for k in 0..200 {
            let d = all.draw(7, k);
            let c = d.camera.unwrap();
            c.validate().unwrap();
            assert!(c.offset_m.iter().all(|v| v.abs() <= 0.05));
            assert!(c.yaw_deg.abs() <= 8.0 && c.pitch_deg.abs() <= 8.0 && c.roll_deg.abs() <= 4.0);
            assert!((0.8..=1.2).contains(&c.focal_scale));
            let y = d.env_yaw_rad.unwrap();
            assert!((0.0..std::f32::consts::TAU).contains(&y));
            let ev = d.env_exposure_ev.unwrap() - liquids_render::background::DEFAULT_EXPOSURE_EV;
            assert!(ev.abs() <= 1.0);
            // The light alone draws the same turn as with the camera on.
            let light = Randomise {
                env_yaw: true,
                ..Randomise::default()
            }
            .draw(7, k);
            assert_eq!(light.env_yaw_rad, Some(y));
            assert_eq!((light.camera, light.liquid_tint), (None, None));
            if let Some(t) = d.liquid_tint {
                t.validate().unwrap();
                assert!(t.turbidity_per_m <= 20.0);
            }
        }
        assert_eq!(all.draw(7, 3), all.draw(7, 3));
        assert_ne!(all.draw(7, 3), all.draw(8, 3));
        let off = Randomise::default().draw(7, 3);
        assert_eq!(
            (
                off.camera,
                off.env_yaw_rad,
                off.env_exposure_ev,
                off.liquid_tint
            ),
            (None, None, None, None)
        );
        let err = Randomise {
            camera_angle_deg: 90.0,
            ..Randomise::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(err.contains("camera_angle_deg"), "{err}");
    }
}
