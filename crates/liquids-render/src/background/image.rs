//! A floating-point RGB image: panoramas, background frames.

use std::path::Path;

use glam::Vec3;

use crate::{Error, Result};

/// A floating-point RGB image, row-major from the top-left.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width (pixels).
    pub width: u32,
    /// Height (pixels).
    pub height: u32,
    /// Pixels, linear 0..1.
    pub pixels: Vec<Vec3>,
}

impl Image {
    /// Converts an 8-bit image.
    pub fn from_rgb8(img: &image::RgbImage) -> Image {
        Image {
            width: img.width(),
            height: img.height(),
            pixels: img
                .pixels()
                .map(|p| Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) / 255.0)
                .collect(),
        }
    }

    /// Reads an image file.
    pub fn open(path: &Path) -> Result<Image> {
        let img = image::open(path).map_err(|e| Error::Image {
            path: path.to_path_buf(),
            what: e.to_string(),
        })?;
        if img.width() == 0 || img.height() == 0 {
            return Err(Error::Image {
                path: path.to_path_buf(),
                what: "image is empty".into(),
            });
        }
        Ok(Image::from_rgb8(&img.to_rgb8()))
    }

    /// Bilinear lookup at `(u, v)` in `[0, 1]^2`, `(0, 0)` the top-left; `wrap_u` wraps
    /// horizontally (panoramas), else clamps.
    pub fn sample(&self, u: f32, v: f32, wrap_u: bool) -> Vec3 {
        let (w, h) = (self.width as i64, self.height as i64);
        let x = u * w as f32 - 0.5;
        let y = (v * h as f32 - 0.5).clamp(0.0, (h - 1) as f32);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let px = |i: i64| {
            if wrap_u {
                i.rem_euclid(w)
            } else {
                i.clamp(0, w - 1)
            }
        };
        let (xa, xb) = (px(x0 as i64), px(x0 as i64 + 1));
        let (ya, yb) = (y0 as i64, (y0 as i64 + 1).min(h - 1));
        let at = |x: i64, y: i64| self.pixels[(y * w + x) as usize];
        let top = at(xa, ya).lerp(at(xb, ya), fx);
        let bottom = at(xa, yb).lerp(at(xb, yb), fx);
        top.lerp(bottom, fy)
    }

    /// Mean colour.
    pub fn mean(&self) -> Vec3 {
        self.pixels.iter().copied().sum::<Vec3>() / self.pixels.len().max(1) as f32
    }
}
