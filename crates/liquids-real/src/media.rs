//! Recordings on disk: a folder of frames (PNG or JPEG, in name order) or a video file
//! (decoded by the `ffmpeg` program), and grey images of any bit depth as `f32`.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::{io_err, Error, Result};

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

/// Whether `p` names an image file we read.
pub fn is_image(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// The frames of a folder, in name order.
pub fn list_frames(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io_err(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_image(p))
        .collect();
    v.sort();
    if v.is_empty() {
        return Err(bad(dir, "no .png or .jpg frames"));
    }
    Ok(v)
}

/// The frame rate ffprobe reports for a video; `None` when ffprobe is missing or silent.
pub fn video_fps(path: &Path) -> Option<f64> {
    let o = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .args(["stream=avg_frame_rate", "-of", "default=nw=1:nk=1"])
        .arg(path)
        .output()
        .ok()?;
    let s = String::from_utf8_lossy(&o.stdout);
    let s = s.trim();
    let (a, b) = s.split_once('/').unwrap_or((s, "1"));
    let (a, b): (f64, f64) = (a.parse().ok()?, b.parse().ok()?);
    (a > 0.0 && b > 0.0).then_some(a / b)
}

/// Decodes the video `path` into `dir/%06d.png` (numbered from 0), 8-bit RGB or, with
/// `gray16`, 16-bit grey.
pub fn decode_video(path: &Path, dir: &Path, gray16: bool) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let o = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-y", "-i"])
        .arg(path)
        .args(["-start_number", "0", "-compression_level", "1", "-pix_fmt"])
        .arg(if gray16 { "gray16be" } else { "rgb24" })
        .arg(dir.join("%06d.png"))
        .output()
        .map_err(|e| {
            bad(
                path,
                format!("decoding a video needs the ffmpeg program ({e}); pass a folder of frames instead"),
            )
        })?;
    if !o.status.success() {
        return Err(bad(
            path,
            format!(
                "ffmpeg could not decode it: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            ),
        ));
    }
    list_frames(dir).map_err(|_| bad(path, "the video has no frames"))
}
