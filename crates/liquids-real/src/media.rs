//! Grey images of any bit depth as `f32` (folders of frames and videos are
//! [`liquids_render::video`]'s).

use std::path::Path;

use crate::{Error, Result};

/// A grey image, row-major from the top-left, in the file's own units (0..255 for 8-bit,
/// 0..65535 for 16-bit files; the luma of colour files).
#[derive(Clone, Debug, PartialEq)]
pub struct Gray {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// Values.
    pub data: Vec<f32>,
    /// The largest value the file could hold (255 or 65535).
    pub full_scale: f32,
}

impl Gray {
    /// The value at pixel `(x, y)`, clamped to the image.
    pub fn at(&self, x: i64, y: i64) -> f32 {
        let x = x.clamp(0, self.width as i64 - 1) as usize;
        let y = y.clamp(0, self.height as i64 - 1) as usize;
        self.data[y * self.width + x]
    }

    /// Bilinear value at index coordinates `(x, y)` (pixel centres at integers); `None`
    /// outside the image (more than half a pixel beyond the outer centres).
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f32> {
        let (w, h) = (self.width as f64, self.height as f64);
        if !(x >= -0.5 && y >= -0.5 && x <= w - 0.5 && y <= h - 0.5) {
            return None;
        }
        let (x, y) = (x.clamp(0.0, w - 1.0), y.clamp(0.0, h - 1.0));
        let (x0, y0) = (x.floor() as i64, y.floor() as i64);
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let a = self.at(x0, y0) * (1.0 - fx) + self.at(x0 + 1, y0) * fx;
        let b = self.at(x0, y0 + 1) * (1.0 - fx) + self.at(x0 + 1, y0 + 1) * fx;
        Some(a * (1.0 - fy) + b * fy)
    }
}

fn bad(path: &Path, what: impl Into<String>) -> Error {
    Error::File {
        path: path.to_path_buf(),
        what: what.into(),
    }
}

/// Reads an image as grey in its own units (16-bit files keep their 16-bit values).
pub fn read_gray(path: &Path) -> Result<Gray> {
    let img = image::open(path).map_err(|e| bad(path, e.to_string()))?;
    let (width, height) = (img.width() as usize, img.height() as usize);
    let full_scale = match img.color() {
        image::ColorType::L8
        | image::ColorType::La8
        | image::ColorType::Rgb8
        | image::ColorType::Rgba8 => 255.0,
        _ => 65535.0,
    };
    let data = match &img {
        image::DynamicImage::ImageLuma16(g) => g.pixels().map(|p| p.0[0] as f32).collect(),
        image::DynamicImage::ImageLuma8(g) => g.pixels().map(|p| p.0[0] as f32).collect(),
        image::DynamicImage::ImageRgb16(_) | image::DynamicImage::ImageRgba16(_) => {
            img.to_luma16().pixels().map(|p| p.0[0] as f32).collect()
        }
        _ => img.to_luma8().pixels().map(|p| p.0[0] as f32).collect(),
    };
    Ok(Gray {
        width,
        height,
        data,
        full_scale,
    })
}
