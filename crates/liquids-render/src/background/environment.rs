//! The environment panorama: an equirectangular image around the scene, seen by every ray
//! that leaves it, and the ambient light it gives.

use std::path::Path;
use std::sync::Arc;

use glam::Vec3;

use super::hdr::{self, Decoded};
use super::image::Image;
use super::procedural::builtin_panorama;
use super::source::Source;
use crate::{Error, Result};

/// Exposure of HDR panoramas when none is given (stops): chosen so that the eight real
/// built-ins look as their photographs do (see the contact sheet `docs/environments.png`).
pub const DEFAULT_EXPOSURE_EV: f32 = 0.0;

/// Largest exposure magnitude accepted (stops).
pub const MAX_EXPOSURE_EV: f32 = 16.0;

/// How a panorama is read and mapped to display values.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PanoramaOptions {
    /// Exposure of an HDR panorama (stops; [`DEFAULT_EXPOSURE_EV`] when `None`).
    pub exposure_ev: Option<f32>,
    /// Accept a panorama that is not 2:1 (it is stretched over the sphere).
    pub any_aspect: bool,
    /// Turn it about `+z` by this many radians (0: as the image is).
    pub yaw_rad: f32,
}

/// An environment panorama: an equirectangular image around the scene, `z` up; the image's
/// centre column looks along `+x`, its top row straight up, and azimuth (from `+x` towards
/// `+y`) grows to the image's left: column `u = 0.5 - azimuth / 360 deg`, row
/// `v = 0.5 - elevation / 180 deg`, so a photograph is seen as it was taken, not mirrored. It may be turned about `z` (a
/// photographic background's slow pan turns it with the backdrop, see
/// [`crate::background::backdrop`]).
#[derive(Clone, Debug)]
pub struct Environment {
    /// Display values, what rays see.
    image: Arc<Image>,
    /// An HDR panorama's linear radiance and the exposure it was mapped at.
    radiance: Option<(Arc<Image>, f32)>,
    /// Mean display colour of the upper hemisphere (the ambient light it gives).
    pub ambient: Vec3,
    /// Turn about `+z` (radians): the panorama seen along `d` is the unturned one along `d`
    /// turned by `-yaw`.
    yaw: f32,
    cos_sin: (f32, f32),
    /// The turn it was loaded with ([`PanoramaOptions::yaw_rad`]), which every later turn
    /// ([`Environment::with_yaw`]) adds to.
    base_yaw: f32,
}

impl Environment {
    /// Loads or generates it.
    pub fn load(src: &Source, opts: &PanoramaOptions) -> Result<Environment> {
        let decoded = match src {
            Source::Builtin(k) => Decoded::Display(builtin_panorama(*k, 1024, 512)),
            Source::Photo(p) => hdr::read_bytes(
                p.exr(),
                Path::new(&format!("built-in panorama {}", p.name())),
                opts.any_aspect,
            )?,
            Source::Path(p) => hdr::read(p, opts.any_aspect)?,
        };
        let env = Environment::from_decoded(decoded, opts.exposure_ev)?;
        Ok(if opts.yaw_rad == 0.0 {
            env
        } else {
            Environment {
                base_yaw: opts.yaw_rad,
                ..env
            }
            .with_yaw(0.0)
        })
    }

    /// From a decoded panorama; `exposure_ev` applies to HDR ones.
    pub fn from_decoded(decoded: Decoded, exposure_ev: Option<f32>) -> Result<Environment> {
        let ev = exposure_ev.unwrap_or(DEFAULT_EXPOSURE_EV);
        check_exposure(ev)?;
        Ok(match decoded {
            Decoded::Display(img) => Environment::from_image(img),
            Decoded::Linear(lin) => {
                let display = hdr::tone_mapped(&lin, ev);
                Environment {
                    radiance: Some((Arc::new(lin), ev)),
                    ..Environment::from_image(display)
                }
            }
        })
    }

    /// From an equirectangular image of display values.
    pub fn from_image(image: Image) -> Environment {
        let upper: Vec3 = image.pixels[..image.pixels.len() / 2].iter().copied().sum();
        let ambient = upper / (image.pixels.len() / 2).max(1) as f32;
        Environment {
            image: Arc::new(image),
            radiance: None,
            ambient,
            yaw: 0.0,
            cos_sin: (1.0, 0.0),
            base_yaw: 0.0,
        }
    }

    /// The equirectangular image of display values.
    pub fn image(&self) -> &Image {
        &self.image
    }

    /// Whether it came from an HDR image (linear radiance).
    pub fn is_hdr(&self) -> bool {
        self.radiance.is_some()
    }

    /// An HDR panorama's linear radiance times its exposure, `2^EV L`, and `EV`: the
    /// radiance a physically based renderer should be given to see the same world.
    pub fn exposed_radiance(&self) -> Option<(Image, f32)> {
        self.radiance.as_ref().map(|(lin, ev)| {
            let k = ev.exp2();
            (
                Image {
                    width: lin.width,
                    height: lin.height,
                    pixels: lin.pixels.iter().map(|&c| c * k).collect(),
                },
                *ev,
            )
        })
    }

    /// The same panorama turned by `yaw` radians about `+z` beyond the turn it was loaded with
    /// (cheap: the image is shared).
    pub fn with_yaw(&self, yaw: f32) -> Environment {
        let yaw = self.base_yaw + yaw;
        Environment {
            yaw,
            cos_sin: (yaw.cos(), yaw.sin()),
            ..self.clone()
        }
    }

    /// Its turn about `+z` (radians), the loaded turn included.
    pub fn yaw(&self) -> f32 {
        self.yaw
    }

    /// The colour seen along unit direction `d`.
    pub fn lookup(&self, d: Vec3) -> Vec3 {
        let d = if self.yaw == 0.0 {
            d
        } else {
            let (c, s) = self.cos_sin;
            Vec3::new(c * d.x + s * d.y, c * d.y - s * d.x, d.z)
        };
        // Azimuth grows to the image's left, as in every equirectangular photograph (and
        // Blender's convention): looking along +x, the camera's right (-y) is the image's right.
        let u = 0.5 - d.y.atan2(d.x) / std::f32::consts::TAU;
        let v = d.z.clamp(-1.0, 1.0).acos() / std::f32::consts::PI;
        self.image.sample(u, v, true)
    }

    /// The direction seen at image point `(u, v)` in `[0, 1]^2` (`(0, 0)` the top-left) of
    /// the unturned panorama: the inverse of [`Environment::lookup`]'s mapping.
    pub fn direction(u: f32, v: f32) -> Vec3 {
        let phi = (0.5 - u) * std::f32::consts::TAU;
        let theta = v * std::f32::consts::PI;
        Vec3::new(
            theta.sin() * phi.cos(),
            theta.sin() * phi.sin(),
            theta.cos(),
        )
    }
}

/// Exposures outside `[-MAX_EXPOSURE_EV, MAX_EXPOSURE_EV]` or non-finite are refused.
pub fn check_exposure(ev: f32) -> Result<()> {
    if ev.is_finite() && ev.abs() <= MAX_EXPOSURE_EV {
        Ok(())
    } else {
        Err(Error::BadValue {
            name: "env_exposure_ev",
            value: ev.to_string(),
            why: format!(
                "must be a finite number of stops in [-{MAX_EXPOSURE_EV}, {MAX_EXPOSURE_EV}]"
            ),
        })
    }
}
