//! The pinhole camera and the rig of 48 named viewpoints (8 azimuths x 2 elevations x
//! 3 distances) aimed at the pour.

use std::fmt;
use std::str::FromStr;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::ray::Ray;
use crate::{Error, Result};

/// Compass direction the camera looks from, seen from above: `n` is `+y`, `e` is `+x` (the
/// source's side).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[allow(missing_docs)]
pub enum Azimuth {
    N,
    Ne,
    E,
    Se,
    S,
    Sw,
    W,
    Nw,
}

impl Azimuth {
    /// All eight, clockwise from north.
    pub const ALL: [Azimuth; 8] = [
        Azimuth::N,
        Azimuth::Ne,
        Azimuth::E,
        Azimuth::Se,
        Azimuth::S,
        Azimuth::Sw,
        Azimuth::W,
        Azimuth::Nw,
    ];

    /// Unit horizontal vector from the focus towards the camera.
    pub fn direction(self) -> Vec3 {
        let k = Azimuth::ALL.iter().position(|&a| a == self).unwrap_or(0) as f32;
        // Clockwise from north (+y) towards east (+x).
        let a = k * std::f32::consts::FRAC_PI_4;
        Vec3::new(a.sin(), a.cos(), 0.0)
    }
}

liquids_scene::cli_names!(Azimuth, "azimuth", {
    N => "n", Ne => "ne", E => "e", Se => "se", S => "s", Sw => "sw", W => "w", Nw => "nw",
});

/// Camera elevation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Elevation {
    /// At the height of the pour's focus, looking horizontally (level with the table).
    Level,
    /// Looking down at 45 degrees.
    Down,
}

impl Elevation {
    /// Both.
    pub const ALL: [Elevation; 2] = [Elevation::Level, Elevation::Down];

    /// Angle below the horizontal (degrees).
    pub fn degrees(self) -> f32 {
        match self {
            Elevation::Level => 0.0,
            Elevation::Down => 45.0,
        }
    }
}

liquids_scene::cli_names!(Elevation, "elevation", { Level => "level", Down => "down" });

/// Camera distance from the focus.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Distance {
    /// 8 units of the original.
    Near,
    /// 10 units of the original.
    Mid,
    /// 12 units of the original.
    Far,
}

/// Metres per scene unit of the original generator (its cup was about 1.7 units tall, ours
/// about 8 cm): the distances 8, 10, 12 become 0.40, 0.50, 0.60 m.
pub const METRES_PER_UNIT: f32 = 0.05;

impl Distance {
    /// All three.
    pub const ALL: [Distance; 3] = [Distance::Near, Distance::Mid, Distance::Far];

    /// Distance from the focus (m).
    pub fn metres(self) -> f32 {
        METRES_PER_UNIT
            * match self {
                Distance::Near => 8.0,
                Distance::Mid => 10.0,
                Distance::Far => 12.0,
            }
    }
}

liquids_scene::cli_names!(Distance, "distance", { Near => "near", Mid => "mid", Far => "far" });

/// One of the 48 viewpoints, named `AZIMUTH-ELEVATION-DISTANCE` (`s-level-mid`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct View {
    /// Where the camera stands, seen from above.
    pub azimuth: Azimuth,
    /// How high.
    pub elevation: Elevation,
    /// How far.
    pub distance: Distance,
}

/// Vertical field of view of every view (degrees).
pub const VFOV_DEG: f32 = 40.0;

impl View {
    /// All 48, azimuth-major.
    pub fn all() -> Vec<View> {
        let mut v = Vec::with_capacity(48);
        for azimuth in Azimuth::ALL {
            for elevation in Elevation::ALL {
                for distance in Distance::ALL {
                    v.push(View {
                        azimuth,
                        elevation,
                        distance,
                    });
                }
            }
        }
        v
    }

    /// The camera of this view aimed at `focus`, for an image `width x height`.
    pub fn camera(&self, focus: Vec3, width: u32, height: u32) -> Camera {
        let el = self.elevation.degrees().to_radians();
        let back = self.azimuth.direction() * el.cos() + Vec3::Z * el.sin();
        Camera::look_at(
            focus + back * self.distance.metres(),
            focus,
            VFOV_DEG,
            width,
            height,
        )
    }
}

impl fmt::Display for View {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}-{}-{}", self.azimuth, self.elevation, self.distance)
    }
}

impl FromStr for View {
    type Err = Error;
    fn from_str(s: &str) -> Result<View> {
        let bad = || Error::UnknownName {
            what: "view",
            given: s.to_string(),
            valid: "AZIMUTH-ELEVATION-DISTANCE with AZIMUTH n|ne|e|se|s|sw|w|nw, \
                    ELEVATION level|down, DISTANCE near|mid|far (e.g. s-level-mid)"
                .to_string(),
        };
        let parts: Vec<&str> = s.split('-').collect();
        let [a, e, d] = parts[..] else {
            return Err(bad());
        };
        Ok(View {
            azimuth: a.parse().map_err(|_| bad())?,
            elevation: e.parse().map_err(|_| bad())?,
            distance: d.parse().map_err(|_| bad())?,
        })
    }
}

impl Serialize for View {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for View {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<View, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Largest image side accepted (pixels), for every camera.
pub const MAX_SIDE: u32 = 8192;

/// A rectangle facing the camera across its whole view: where the background plane stands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneFrame {
    /// Centre (m).
    pub centre: Vec3,
    /// Unit normal, towards the camera.
    pub normal: Vec3,
    /// Unit image-right direction in the plane.
    pub right: Vec3,
    /// Unit image-up direction in the plane.
    pub up: Vec3,
    /// Half width and half height (m).
    pub half: (f32, f32),
}

impl PlaneFrame {
    /// The point at `(x, y)` in `[-1, 1]^2` (`x` right, `y` up).
    pub fn at(&self, x: f32, y: f32) -> Vec3 {
        self.centre + self.right * (x * self.half.0) + self.up * (y * self.half.1)
    }
}

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Eye position (m).
    pub eye: Vec3,
    /// Unit viewing direction.
    pub forward: Vec3,
    /// Unit image-right direction.
    pub right: Vec3,
    /// Unit image-up direction.
    pub up: Vec3,
    /// Vertical field of view (degrees).
    pub vfov_deg: f32,
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
}

impl Camera {
    /// The plane `behind` metres beyond `focus` along the camera's axis, just filling its view
    /// (2 % margin).
    pub fn plane_behind(&self, focus: Vec3, behind: f32) -> PlaneFrame {
        let dist = (focus - self.eye).dot(self.forward) + behind;
        let half_h = dist * self.tan_half() * 1.02;
        let half_w = half_h * self.width as f32 / self.height as f32;
        PlaneFrame {
            centre: self.eye + self.forward * dist,
            normal: -self.forward,
            right: self.right,
            up: self.up,
            half: (half_w, half_h),
        }
    }

    /// A camera at `eye` looking at `target`, world `z` up (or `y` when looking straight down).
    pub fn look_at(eye: Vec3, target: Vec3, vfov_deg: f32, width: u32, height: u32) -> Camera {
        let forward = (target - eye).normalize();
        let world_up = if forward.cross(Vec3::Z).length() < 1e-6 {
            Vec3::Y
        } else {
            Vec3::Z
        };
        let right = forward.cross(world_up).normalize();
        let up = right.cross(forward);
        Camera {
            eye,
            forward,
            right,
            up,
            vfov_deg,
            width,
            height,
        }
    }

    /// Half the image height at unit distance.
    pub fn tan_half(&self) -> f32 {
        (0.5 * self.vfov_deg.to_radians()).tan()
    }

    /// The ray through image point `(x, y)` in pixels, `(0, 0)` the top-left corner of the
    /// top-left pixel (its centre is `(0.5, 0.5)`).
    pub fn ray(&self, x: f32, y: f32) -> Ray {
        let th = self.tan_half();
        let aspect = self.width as f32 / self.height as f32;
        let sx = (2.0 * x / self.width as f32 - 1.0) * th * aspect;
        let sy = (1.0 - 2.0 * y / self.height as f32) * th;
        Ray::new(self.eye, self.forward + sx * self.right + sy * self.up)
    }

    /// The image point `(x, y)` of world point `p` and its depth along `forward`; `None`
    /// behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32, f32)> {
        let q = p - self.eye;
        let z = q.dot(self.forward);
        if z <= 0.0 {
            return None;
        }
        let th = self.tan_half();
        let aspect = self.width as f32 / self.height as f32;
        let sx = q.dot(self.right) / z / (th * aspect);
        let sy = q.dot(self.up) / z / th;
        Some((
            0.5 * (sx + 1.0) * self.width as f32,
            0.5 * (1.0 - sy) * self.height as f32,
            z,
        ))
    }
}

/// A camera moved off its view's pose: the domain randomisation of viewpoint and lens, so
/// that a network sees the pour from more places than the 48 named views (each a fixed pose
/// relative to the pour) and learns the liquid's look rather than where in the image it
/// stands. Labels and depth follow the moved camera exactly.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraJitter {
    /// The eye moved by this in world coordinates (m; `x` east, `y` north, `z` up).
    pub offset_m: [f32; 3],
    /// Turned about the world's vertical (degrees, positive: to the left, counter-clockwise
    /// seen from above).
    pub yaw_deg: f32,
    /// Tilted about the image's right axis (degrees, positive: up).
    pub pitch_deg: f32,
    /// Rolled about the viewing direction (degrees, positive: counter-clockwise as seen).
    pub roll_deg: f32,
    /// Focal length over the view's (unitless; 1: [`VFOV_DEG`]; above 1 zooms in).
    pub focal_scale: f32,
}

/// The largest eye offset [`CameraJitter::validate`] accepts, per axis (m).
pub const MAX_JITTER_OFFSET_M: f32 = 0.25;
/// The largest turn [`CameraJitter::validate`] accepts, per angle (degrees).
pub const MAX_JITTER_ANGLE_DEG: f32 = 30.0;
/// The focal scales [`CameraJitter::validate`] accepts.
pub const JITTER_FOCAL_SCALES: std::ops::RangeInclusive<f32> = 0.5..=2.0;

impl CameraJitter {
    /// No move: the view's camera.
    pub const NONE: CameraJitter = CameraJitter {
        offset_m: [0.0; 3],
        yaw_deg: 0.0,
        pitch_deg: 0.0,
        roll_deg: 0.0,
        focal_scale: 1.0,
    };

    /// Checks every value, naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: f32, why: String| Error::BadValue {
            name,
            value: value.to_string(),
            why,
        };
        for v in self.offset_m {
            if !(v.is_finite() && v.abs() <= MAX_JITTER_OFFSET_M) {
                return Err(bad(
                    "camera_jitter.offset_m",
                    v,
                    format!("must be within +-{MAX_JITTER_OFFSET_M} m"),
                ));
            }
        }
        for (name, v) in [
            ("camera_jitter.yaw_deg", self.yaw_deg),
            ("camera_jitter.pitch_deg", self.pitch_deg),
            ("camera_jitter.roll_deg", self.roll_deg),
        ] {
            if !(v.is_finite() && v.abs() <= MAX_JITTER_ANGLE_DEG) {
                return Err(bad(
                    name,
                    v,
                    format!("must be within +-{MAX_JITTER_ANGLE_DEG} degrees"),
                ));
            }
        }
        if !(self.focal_scale.is_finite() && JITTER_FOCAL_SCALES.contains(&self.focal_scale)) {
            return Err(bad(
                "camera_jitter.focal_scale",
                self.focal_scale,
                format!(
                    "must be in [{}, {}]",
                    JITTER_FOCAL_SCALES.start(),
                    JITTER_FOCAL_SCALES.end()
                ),
            ));
        }
        Ok(())
    }
}

impl Camera {
    /// This camera moved by `j`: the eye offset, then yaw about the world's `z`, pitch about
    /// the (turned) right axis, roll about the (turned) viewing direction, and the focal
    /// length scaled (the vertical field of view `2 atan(tan(vfov / 2) / focal_scale)`).
    pub fn jittered(&self, j: &CameraJitter) -> Camera {
        use glam::Quat;
        let yaw = Quat::from_axis_angle(Vec3::Z, j.yaw_deg.to_radians());
        let (f1, r1, u1) = (yaw * self.forward, yaw * self.right, yaw * self.up);
        let pitch = Quat::from_axis_angle(r1, j.pitch_deg.to_radians());
        let (f2, u2) = (pitch * f1, pitch * u1);
        let roll = Quat::from_axis_angle(f2, -j.roll_deg.to_radians());
        let (r3, u3) = (roll * r1, roll * u2);
        let vfov = 2.0 * (self.tan_half() / j.focal_scale).atan().to_degrees();
        Camera {
            eye: self.eye + Vec3::from_array(j.offset_m),
            forward: f2.normalize(),
            right: r3.normalize(),
            up: u3.normalize(),
            vfov_deg: vfov,
            width: self.width,
            height: self.height,
        }
    }
}

/// The fixed sub-pixel sample positions of `spp` samples, in `[0, 1)^2`: an `n x n` stratified
/// grid of cell centres when `spp = n * n`, the pixel centre for 1, else `spp` rows of a
/// rank-1 lattice (one sample per row and per column stratum).
pub fn sample_pattern(spp: u32) -> Vec<(f32, f32)> {
    let spp = spp.max(1);
    let n = (spp as f64).sqrt().round() as u32;
    if n * n == spp {
        let mut v = Vec::with_capacity(spp as usize);
        for j in 0..n {
            for i in 0..n {
                v.push(((i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32));
            }
        }
        return v;
    }
    // Golden-ratio lattice: x stratified, y spread by the golden ratio.
    let g = 0.618_034f64;
    (0..spp)
        .map(|k| {
            (
                ((k as f64 + 0.5) / spp as f64) as f32,
                ((0.5 + k as f64 * g).fract()) as f32,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn there_are_48_distinct_views_and_names_round_trip() {
        let all = View::all();
        assert_eq!(all.len(), 48);
        for v in &all {
            let back: View = v.to_string().parse().unwrap();
            assert_eq!(&back, v);
        }
        let mut names: Vec<String> = all.iter().map(|v| v.to_string()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 48);
        let err = "s-up-mid".parse::<View>().unwrap_err().to_string();
        assert!(err.contains("s-up-mid") && err.contains("level"), "{err}");
    }

    #[test]
    fn every_view_looks_at_the_focus_from_its_distance() {
        let focus = Vec3::new(0.05, 0.0, 0.12);
        for v in View::all() {
            let c = v.camera(focus, 400, 300);
            assert!(((c.eye - focus).length() - v.distance.metres()).abs() < 1e-5);
            let (x, y, _) = c.project(focus).unwrap();
            assert!(
                (x - 200.0).abs() < 1e-3 && (y - 150.0).abs() < 1e-3,
                "{v}: {x} {y}"
            );
        }
        let s = View {
            azimuth: Azimuth::S,
            elevation: Elevation::Down,
            distance: Distance::Mid,
        }
        .camera(focus, 400, 300);
        assert!(s.eye.y < focus.y && s.eye.z > focus.z);
        assert!((s.forward.z + 45f32.to_radians().sin()).abs() < 1e-5);
    }

    #[test]
    fn a_jittered_camera_moves_turns_and_zooms_as_its_fields_say() {
        let focus = Vec3::new(0.05, 0.0, 0.12);
        let c = View::all()[0].camera(focus, 400, 300);
        let none = CameraJitter::NONE;
        let same = c.jittered(&none);
        assert!((same.eye - c.eye).length() < 1e-7 && (same.forward - c.forward).length() < 1e-6);
        assert!((same.vfov_deg - c.vfov_deg).abs() < 1e-4);
        // Turned to the left, the focus moves right in the image; tilted up, it moves down.
        let (x, y, _) = c
            .jittered(&CameraJitter {
                yaw_deg: 5.0,
                ..none
            })
            .project(focus)
            .unwrap();
        assert!(x > 210.0 && (y - 150.0).abs() < 1.0, "{x} {y}");
        let (x, y, _) = c
            .jittered(&CameraJitter {
                pitch_deg: 5.0,
                ..none
            })
            .project(focus)
            .unwrap();
        assert!(y > 160.0 && (x - 200.0).abs() < 1e-2, "{x} {y}");
        // Rolled, the frame stays orthonormal and the centre stays put.
        let r = c.jittered(&CameraJitter {
            roll_deg: 10.0,
            ..none
        });
        assert!(r.right.dot(r.up).abs() < 1e-6 && r.forward.dot(r.right).abs() < 1e-6);
        let (x, y, _) = r.project(focus).unwrap();
        assert!((x - 200.0).abs() < 1e-2 && (y - 150.0).abs() < 1e-2);
        // A longer focal length narrows the field: a point off-centre moves outwards.
        let off = focus + c.right * 0.02;
        let (x1, _, _) = c.project(off).unwrap();
        let (x2, _, _) = c
            .jittered(&CameraJitter {
                focal_scale: 1.5,
                ..none
            })
            .project(off)
            .unwrap();
        assert!(
            ((x2 - 200.0) / (x1 - 200.0) - 1.5).abs() < 1e-3,
            "{x1} {x2}"
        );
        let err = CameraJitter {
            pitch_deg: 45.0,
            ..none
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(err.contains("pitch_deg"), "{err}");
    }

    #[test]
    fn rays_and_projection_are_inverse() {
        let c = Camera::look_at(Vec3::new(0.3, -0.5, 0.2), Vec3::ZERO, 40.0, 400, 300);
        for (x, y) in [(0.5, 0.5), (200.0, 150.0), (399.5, 10.25)] {
            let r = c.ray(x, y);
            let (px, py, _) = c.project(r.at(0.7)).unwrap();
            assert!((px - x).abs() < 1e-3 && (py - y).abs() < 1e-3);
        }
    }

    #[test]
    fn sample_patterns_are_stratified() {
        assert_eq!(sample_pattern(1), vec![(0.5, 0.5)]);
        let p = sample_pattern(4);
        assert_eq!(
            p,
            vec![(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)]
        );
        let p = sample_pattern(8);
        assert_eq!(p.len(), 8);
        let mut xs: Vec<usize> = p.iter().map(|s| (s.0 * 8.0) as usize).collect();
        xs.sort();
        assert_eq!(xs, (0..8).collect::<Vec<_>>());
    }
}
