//! A thermal camera beside the colour camera, the synthetic rig for real-video labelling
//! (spec section 8): the heated liquid is hot and everything else near room temperature, seen
//! through the sensor's blur and noise; and a heated calibration checkerboard lying on the
//! table, printed black and white for the colour camera and warm / cool for the thermal one.
//!
//! Thermal images are 16-bit grey PNGs of temperature in centikelvin (value = round(100 K), as
//! radiometric cameras export it): 22 °C is 29,515.

use std::sync::Arc;

use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::bvh::Bvh;
use crate::camera::{sample_pattern, Camera};
use crate::texture::Texture;
use crate::trace::{Instance, Object, World};
use crate::{Error, Result};

/// PNG value per kelvin.
pub const KELVIN_SCALE: f32 = 100.0;

/// 0 °C in kelvin.
pub const ZERO_CELSIUS_K: f32 = 273.15;

/// The thermal camera and the temperatures it sees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ThermalConfig {
    /// Position of the thermal camera's eye in the colour camera's frame (m along its right,
    /// up and forward axes). The default, a few millimetres, is the alignment error of a
    /// beam-splitter rig (both cameras looking through one dichroic mirror); a side-by-side
    /// rig has a baseline of centimetres, and then liquid above the table plane is misplaced
    /// by parallax.
    pub offset_m: [f32; 3],
    /// Rotation of the thermal camera relative to the colour camera (degrees): yaw about its
    /// up axis, pitch about its right axis, roll about its viewing axis, applied in that order.
    pub rotation_deg: [f32; 3],
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Vertical field of view (degrees); the colour camera's when absent.
    pub vfov_deg: Option<f32>,
    /// Heated liquid (°C).
    pub liquid_c: f32,
    /// Source container (°C): warmed a little by the liquid it held.
    pub cup_c: f32,
    /// Target container (°C).
    pub bowl_c: f32,
    /// Table top (°C).
    pub table_c: f32,
    /// Everything behind the table: walls, people far away (°C).
    pub background_c: f32,
    /// Calibration board, the squares that are black to the colour camera: they absorb the
    /// heat lamp (°C).
    pub board_hot_c: f32,
    /// Calibration board, the white squares (°C).
    pub board_cool_c: f32,
    /// Standard deviation of the sensor's Gaussian blur (thermal pixels).
    pub blur_px: f32,
    /// Standard deviation of the sensor noise (K), independent per pixel and frame.
    pub noise_k: f32,
    /// Samples per pixel (fixed stratified pattern, box filter).
    pub spp: u32,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for ThermalConfig {
    fn default() -> Self {
        ThermalConfig {
            offset_m: [0.003, -0.002, 0.0],
            rotation_deg: [1.0, -0.7, 2.0],
            width: 320,
            height: 240,
            vfov_deg: None,
            liquid_c: 45.0,
            cup_c: 26.0,
            bowl_c: 22.5,
            table_c: 21.5,
            background_c: 20.5,
            board_hot_c: 34.0,
            board_cool_c: 24.0,
            blur_px: 0.7,
            noise_k: 0.1,
            spp: 4,
            seed: 0,
        }
    }
}

impl ThermalConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: String, why: &str| {
            Err(Error::BadValue {
                name,
                value,
                why: why.into(),
            })
        };
        if !(1..=crate::camera::MAX_SIDE).contains(&self.width)
            || !(1..=crate::camera::MAX_SIDE).contains(&self.height)
        {
            return bad(
                "thermal size",
                format!("{}x{}", self.width, self.height),
                "each side must be 1..8192 pixels",
            );
        }
        if let Some(v) = self.vfov_deg {
            if !(v > 1.0 && v < 170.0) {
                return bad(
                    "thermal vfov_deg",
                    v.to_string(),
                    "must be in (1, 170) degrees",
                );
            }
        }
        if !(self.blur_px >= 0.0 && self.blur_px <= 20.0) {
            return bad(
                "thermal blur_px",
                self.blur_px.to_string(),
                "must be in [0, 20]",
            );
        }
        if !(self.noise_k >= 0.0 && self.noise_k <= 50.0) {
            return bad(
                "thermal noise_k",
                self.noise_k.to_string(),
                "must be in [0, 50]",
            );
        }
        if self.spp == 0 || self.spp > 256 {
            return bad("thermal spp", self.spp.to_string(), "must be 1..256");
        }
        let temps = [
            self.liquid_c,
            self.cup_c,
            self.bowl_c,
            self.table_c,
            self.background_c,
            self.board_hot_c,
            self.board_cool_c,
        ];
        if temps.iter().any(|t| !(*t > -200.0 && *t < 300.0)) {
            return bad(
                "thermal temperatures",
                format!("{temps:?}"),
                "must be in (-200, 300) °C",
            );
        }
        if self
            .rotation_deg
            .iter()
            .any(|v| !v.is_finite() || v.abs() > 45.0)
        {
            return bad(
                "thermal rotation_deg",
                format!("{:?}", self.rotation_deg),
                "each angle must be within 45 degrees",
            );
        }
        if self
            .offset_m
            .iter()
            .any(|v| !v.is_finite() || v.abs() > 1.0)
        {
            return bad(
                "thermal offset_m",
                format!("{:?}", self.offset_m),
                "each component must be within 1 m",
            );
        }
        Ok(())
    }

    /// The thermal camera of a rig whose colour camera is `rgb`.
    pub fn camera(&self, rgb: &Camera) -> Camera {
        let [r, u, f] = self.offset_m;
        let [yaw, pitch, roll] = self.rotation_deg.map(f32::to_radians);
        let q = glam::Quat::from_axis_angle(rgb.forward, roll)
            * glam::Quat::from_axis_angle(rgb.right, pitch)
            * glam::Quat::from_axis_angle(rgb.up, yaw);
        Camera {
            eye: rgb.eye + r * rgb.right + u * rgb.up + f * rgb.forward,
            forward: (q * rgb.forward).normalize(),
            right: (q * rgb.right).normalize(),
            up: (q * rgb.up).normalize(),
            vfov_deg: self.vfov_deg.unwrap_or(rgb.vfov_deg),
            width: self.width,
            height: self.height,
        }
    }
}

/// A checkerboard lying on the table top (z = 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationBoard {
    /// Squares along x and y; the inner corners are one fewer each way.
    pub squares: [u32; 2],
    /// Side of a square (m).
    pub square_m: f32,
    /// Centre of the board on the table (m).
    pub centre: [f32; 2],
}

/// Height of the board's printed face above the table top (m).
const BOARD_LIFT: f32 = 0.001;

impl CalibrationBoard {
    /// The default board (9 x 7 squares of 25 mm) centred under `focus`.
    pub fn under(focus: Vec3) -> CalibrationBoard {
        CalibrationBoard {
            squares: [9, 7],
            square_m: 0.025,
            centre: [focus.x, focus.y],
        }
    }

    /// The corner of square (0, 0) on the table (m).
    pub fn origin(&self) -> Vec3 {
        Vec3::new(
            self.centre[0] - 0.5 * self.squares[0] as f32 * self.square_m,
            self.centre[1] - 0.5 * self.squares[1] as f32 * self.square_m,
            BOARD_LIFT,
        )
    }

    /// The board as an instance to trace (a label-less part of the table).
    pub fn instance(&self) -> Instance {
        let (w, h) = (
            self.squares[0] as f32 * self.square_m,
            self.squares[1] as f32 * self.square_m,
        );
        let positions = vec![
            Vec3::ZERO,
            Vec3::new(w, 0.0, 0.0),
            Vec3::new(w, h, 0.0),
            Vec3::new(0.0, h, 0.0),
        ];
        let normals = vec![Vec3::Z; 4];
        let bvh = Arc::new(Bvh::build(&positions, &normals, &[[0, 1, 2], [0, 2, 3]]));
        let pose = liquids_scene::Pose {
            translation: self.origin(),
            ..liquids_scene::Pose::IDENTITY
        };
        Instance::new(
            Object::Table,
            bvh,
            pose,
            Some(Texture::board(self.square_m)),
        )
    }

    /// Whether the world point `p` (on the board's face) is on a dark square; `None` off the
    /// board.
    pub fn dark_at(&self, p: Vec3) -> Option<bool> {
        let q = p - self.origin();
        if (q.z).abs() > 0.5 * BOARD_LIFT {
            return None;
        }
        let (i, j) = (
            (q.x / self.square_m).floor() as i64,
            (q.y / self.square_m).floor() as i64,
        );
        if i < 0 || j < 0 || i >= self.squares[0] as i64 || j >= self.squares[1] as i64 {
            return None;
        }
        Some((i + j).rem_euclid(2) == 0)
    }

    /// The inner corners (world, m), row by row along x.
    pub fn inner_corners(&self) -> Vec<Vec3> {
        let o = self.origin();
        let mut v = Vec::new();
        for j in 1..self.squares[1] {
            for i in 1..self.squares[0] {
                v.push(o + Vec3::new(i as f32, j as f32, 0.0) * self.square_m);
            }
        }
        v
    }
}

/// 64-bit mix (splitmix64's finaliser).
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A standard normal number that depends on `(seed, frame, pixel)` only (Box-Muller).
fn gaussian(seed: u64, frame: u64, pixel: u64) -> f32 {
    let h = mix(mix(mix(seed) ^ frame) ^ pixel);
    let u1 = ((h >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = ((mix(h) >> 11) as f64) / (1u64 << 53) as f64;
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

/// Separable Gaussian blur of a `w x h` image (edges clamped).
fn blur(img: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    if sigma <= 0.0 {
        return img.to_vec();
    }
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f32> = (-r..=r)
        .map(|d| (-(d * d) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / sum).collect();
    let mut tmp = vec![0f32; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let xx = (x as i64 + i as i64 - r).clamp(0, w as i64 - 1) as usize;
                acc += kv * img[y * w + xx];
            }
            *out = acc;
        }
    });
    let mut out = vec![0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, o) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, kv) in k.iter().enumerate() {
                let yy = (y as i64 + i as i64 - r).clamp(0, h as i64 - 1) as usize;
                acc += kv * tmp[yy * w + x];
            }
            *o = acc;
        }
    });
    out
}

/// Temperature (°C) seen along the ray through image point `(x, y)`.
fn temperature(
    world: &World,
    camera: &Camera,
    cfg: &ThermalConfig,
    board: Option<&CalibrationBoard>,
    x: f32,
    y: f32,
) -> f32 {
    let r = camera.ray(x, y);
    let d = world.object_distances(&r);
    let mut k = None;
    for i in 0..4 {
        if d[i].is_finite() && k.is_none_or(|j: usize| d[i] < d[j]) {
            k = Some(i);
        }
    }
    match k {
        Some(0) => cfg.cup_c,
        Some(1) => cfg.bowl_c,
        Some(2) => cfg.liquid_c,
        Some(_) => match board.and_then(|b| b.dark_at(r.at(d[3]))) {
            Some(true) => cfg.board_hot_c,
            Some(false) => cfg.board_cool_c,
            None => cfg.table_c,
        },
        None => cfg.background_c,
    }
}

/// The thermal image of `world` from `camera` (centikelvin, row-major from the top-left);
/// `frame` seeds the noise with `cfg.seed`.
pub fn render_thermal(
    world: &World,
    camera: &Camera,
    cfg: &ThermalConfig,
    board: Option<&CalibrationBoard>,
    frame: u64,
) -> Vec<u16> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let samples = sample_pattern(cfg.spp);
    let mut t = vec![0f32; w * h];
    t.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, px) in row.iter_mut().enumerate() {
            let s: f32 = samples
                .iter()
                .map(|&(sx, sy)| {
                    temperature(world, camera, cfg, board, x as f32 + sx, y as f32 + sy)
                })
                .sum();
            *px = s / samples.len() as f32;
        }
    });
    let t = blur(&t, w, h, cfg.blur_px);
    t.iter()
        .enumerate()
        .map(|(i, c)| {
            let n = cfg.noise_k * gaussian(cfg.seed, frame, i as u64);
            ((c + ZERO_CELSIUS_K + n) * KELVIN_SCALE)
                .round()
                .clamp(0.0, 65535.0) as u16
        })
        .collect()
}

/// Celsius of a thermal PNG value.
pub fn celsius(v: u16) -> f32 {
    v as f32 / KELVIN_SCALE - ZERO_CELSIUS_K
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noise_is_standard_normal_and_depends_on_frame_and_pixel_only() {
        let v: Vec<f32> = (0..20_000).map(|i| gaussian(7, 3, i)).collect();
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / v.len() as f32;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
        assert_eq!(gaussian(7, 3, 11), gaussian(7, 3, 11));
        assert_ne!(gaussian(7, 3, 11), gaussian(7, 4, 11));
    }

    #[test]
    fn blur_keeps_the_mean_of_a_flat_image_and_spreads_a_point() {
        let (w, h) = (9, 9);
        let flat = blur(&vec![5.0; w * h], w, h, 1.0);
        assert!(flat.iter().all(|v| (v - 5.0).abs() < 1e-5));
        let mut p = vec![0.0; w * h];
        p[4 * w + 4] = 1.0;
        let b = blur(&p, w, h, 1.0);
        assert!((b.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        assert!(b[4 * w + 4] < 0.2 && b[4 * w + 5] > 0.05);
    }

    #[test]
    fn the_board_is_dark_at_its_first_square_and_has_inner_corners_between_squares() {
        let b = CalibrationBoard::under(Vec3::ZERO);
        let o = b.origin();
        let s = b.square_m;
        assert_eq!(b.dark_at(o + Vec3::new(0.5 * s, 0.5 * s, 0.0)), Some(true));
        assert_eq!(b.dark_at(o + Vec3::new(1.5 * s, 0.5 * s, 0.0)), Some(false));
        assert_eq!(b.dark_at(o + Vec3::new(-0.5 * s, 0.5 * s, 0.0)), None);
        let c = b.inner_corners();
        assert_eq!(c.len(), 8 * 6);
        assert!((c[0] - (o + Vec3::new(s, s, 0.0))).length() < 1e-6);
    }

    #[test]
    fn the_thermal_camera_is_offset_and_rotated_in_the_colour_cameras_frame() {
        let rgb = Camera::look_at(Vec3::new(0.0, -1.0, 0.5), Vec3::ZERO, 40.0, 400, 300);
        let cfg = ThermalConfig {
            offset_m: [0.04, 0.0, 0.0],
            rotation_deg: [0.0; 3],
            width: 320,
            height: 240,
            ..Default::default()
        };
        let t = cfg.camera(&rgb);
        assert!((t.eye - rgb.eye - 0.04 * rgb.right).length() < 1e-6);
        assert!((t.forward - rgb.forward).length() < 1e-6);
        assert_eq!((t.width, t.vfov_deg), (320, 40.0));
        let rolled = ThermalConfig {
            rotation_deg: [0.0, 0.0, 90.0],
            ..cfg
        }
        .camera(&rgb);
        assert!((rolled.forward - rgb.forward).length() < 1e-5);
        assert!(rolled.right.dot(rgb.up).abs() > 0.999);
        assert!(
            (celsius(((22.0 + ZERO_CELSIUS_K) * KELVIN_SCALE).round() as u16) - 22.0).abs() < 0.006
        );
    }
}
