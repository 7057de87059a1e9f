//! Photographic backgrounds: the background plane shows a real panorama as the camera sees
//! it, so that the backdrop and the environment (reflections, refractions, ambient) agree.
//! Like the paper's lab videos it moves: the panorama pans slowly about the vertical (the
//! environment turns with it, frame by frame), and people walk past in front of it, lit by
//! the panorama's ambient light (dark figures at night).

use glam::Vec3;

use super::environment::Environment;
use super::image::Image;
use super::photo::Photo;
use super::procedural::{Look, Walkers};
use crate::camera::{Camera, PlaneFrame};

/// Speed of the slow pan (degrees per second); odd-numbered panoramas pan the other way.
pub const PAN_DEG_PER_S: f32 = 1.5;

/// A photographic background for one camera.
#[derive(Debug)]
pub struct PhotoBackdrop {
    env: Environment,
    eye: Vec3,
    plane: PlaneFrame,
    width: u32,
    height: u32,
    walkers: Walkers,
    /// Brightness of the scene for the people passing (0.15..1).
    light: f32,
    /// Pan rate (radians per second, signed).
    pan: f32,
}

impl PhotoBackdrop {
    /// The backdrop of `photo` (already loaded as `env`, unturned) on the plane `behind` metres
    /// beyond `focus`, at the camera's resolution.
    pub fn new(photo: Photo, env: &Environment, camera: &Camera, focus: Vec3, behind: f32) -> Self {
        let k = photo.index();
        let a = env.ambient;
        let luma = 0.2126 * a.x + 0.7152 * a.y + 0.0722 * a.z;
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        PhotoBackdrop {
            env: env.with_yaw(0.0),
            eye: camera.eye,
            plane: camera.plane_behind(focus, behind),
            width: camera.width,
            height: camera.height,
            walkers: Walkers::new(3 + k % 3, 200.0 + 7.0 * k as f32),
            light: (luma / 0.6).clamp(0.15, 1.0),
            pan: sign * PAN_DEG_PER_S.to_radians(),
        }
    }

    /// The panorama's turn about `+z` at time `t` (s): the environment of that frame must be
    /// turned by the same (`Environment::with_yaw`).
    pub fn yaw(&self, t: f32) -> f32 {
        self.pan * t
    }

    /// The plane's image at time `t` (s).
    pub fn frame(&self, t: f32) -> Image {
        let env = self.env.with_yaw(self.yaw(t));
        let (w, h) = (self.width, self.height);
        let aspect = w as f32 / h as f32;
        let mut pixels = Vec::with_capacity((w * h) as usize);
        for j in 0..h {
            for i in 0..w {
                // The plane point this pixel shows (as BackgroundPlane samples it), and the
                // panorama in the direction the camera sees it.
                let u = (i as f32 + 0.5) / w as f32;
                let v = (j as f32 + 0.5) / h as f32;
                let q = self.plane.at(2.0 * u - 1.0, 1.0 - 2.0 * v);
                let c = env.lookup((q - self.eye).normalize());
                let (x, y) = ((i as f32 + 0.5) / h as f32, 1.0 - v);
                pixels.push(self.walkers.paint(
                    c,
                    x,
                    y,
                    t,
                    aspect,
                    Look::Silhouette { light: self.light },
                ));
            }
        }
        Image {
            width: w,
            height: h,
            pixels,
        }
    }
}
