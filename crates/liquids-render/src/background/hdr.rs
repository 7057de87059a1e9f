//! Reading panorama files: OpenEXR and Radiance `.hdr` (linear radiance), PNG and JPEG
//! (display values), each checked before use.
//!
//! Checks, each a clear error naming the file: the file decodes (a corrupt or truncated file
//! fails here); it is at most [`MAX_WIDTH`] pixels wide (checked from the header, before any
//! pixel is decoded); it is 2:1, as an equirectangular panorama is, unless `any_aspect`; and
//! no HDR pixel is NaN or infinite (the first bad one is named).

use std::io::{BufRead, Seek};
use std::path::Path;

use glam::Vec3;
use image::{DynamicImage, ImageDecoder, ImageReader};

use super::image::Image;
use crate::{Error, Result};

/// Widest panorama accepted (pixels).
pub const MAX_WIDTH: u32 = 16384;

/// A decoded panorama file.
#[derive(Clone, Debug, PartialEq)]
pub enum Decoded {
    /// An 8-bit image: display values in `[0, 1]`, used as they are.
    Display(Image),
    /// An HDR image: linear radiance (relative units), mapped to display values by
    /// [`crate::tone::tone_map`] at an exposure.
    Linear(Image),
}

/// Reads the panorama file at `path`.
pub fn read(path: &Path, any_aspect: bool) -> Result<Decoded> {
    let reader = ImageReader::open(path).map_err(crate::io_err(path))?;
    decode(reader, path, any_aspect)
}

/// Decodes a panorama held in memory; `name` names it in errors.
pub fn read_bytes(bytes: &[u8], name: &Path, any_aspect: bool) -> Result<Decoded> {
    decode(
        ImageReader::new(std::io::Cursor::new(bytes)),
        name,
        any_aspect,
    )
}

fn decode<R: BufRead + Seek>(
    reader: ImageReader<R>,
    path: &Path,
    any_aspect: bool,
) -> Result<Decoded> {
    let bad = |what: String| Error::Image {
        path: path.to_path_buf(),
        what,
    };
    let reader = reader
        .with_guessed_format()
        .map_err(|e| bad(format!("cannot read it: {e}")))?;
    let format = reader.format();
    let decoder = reader.into_decoder().map_err(|e| bad(explain(e, format)))?;
    let (w, h) = decoder.dimensions();
    if w > MAX_WIDTH {
        return Err(bad(format!(
            "the panorama is {w} pixels wide; at most {MAX_WIDTH} are accepted"
        )));
    }
    if w == 0 || h == 0 {
        return Err(bad("the image is empty".into()));
    }
    if u64::from(w) * u64::from(h) > u64::from(MAX_WIDTH) * u64::from(MAX_WIDTH / 2) {
        return Err(bad(format!(
            "the panorama is {w}x{h}; at most {MAX_WIDTH}x{} pixels are accepted",
            MAX_WIDTH / 2
        )));
    }
    if !any_aspect && w != 2 * h {
        return Err(bad(format!(
            "the panorama is {w}x{h}, not 2:1 as an equirectangular panorama is \
             (pass --env-any-aspect to use it stretched)"
        )));
    }
    let img = DynamicImage::from_decoder(decoder).map_err(|e| bad(explain(e, format)))?;
    let hdr = matches!(
        img,
        DynamicImage::ImageRgb32F(_) | DynamicImage::ImageRgba32F(_)
    );
    if !hdr {
        return Ok(Decoded::Display(Image::from_rgb8(&img.to_rgb8())));
    }
    let rgb = img.into_rgb32f();
    if let Some((k, p)) = rgb
        .pixels()
        .enumerate()
        .find(|(_, p)| p.0.iter().any(|v| !v.is_finite()))
    {
        let (x, y) = (k as u32 % w, k as u32 / w);
        return Err(bad(format!(
            "pixel ({x}, {y}) (column, row from the top-left) is {:?}; NaN and infinite \
             radiance are refused",
            p.0
        )));
    }
    Ok(Decoded::Linear(Image {
        width: w,
        height: h,
        pixels: rgb.pixels().map(|p| Vec3::new(p[0], p[1], p[2])).collect(),
    }))
}

/// The decoder's error, with what to do about the one limitation users meet.
fn explain(e: image::ImageError, format: Option<image::ImageFormat>) -> String {
    let msg = e.to_string();
    if format == Some(image::ImageFormat::OpenExr) && msg.to_ascii_lowercase().contains("dwa") {
        return format!(
            "{msg} (OpenEXR's lossy DWAA/DWAB compression cannot be decoded here; re-save the \
             file with ZIP or PIZ compression, e.g. from Blender or with the OpenEXR Python package)"
        );
    }
    if format.is_none() {
        return format!("{msg} (panoramas may be OpenEXR, Radiance .hdr, PNG or JPEG)");
    }
    msg
}

/// The display image of linear radiance `lin` at exposure `ev` (stops), by
/// [`crate::tone::tone_map`] per channel.
pub fn tone_mapped(lin: &Image, ev: f32) -> Image {
    let t = |l: f32| crate::tone::tone_map(l, ev);
    Image {
        width: lin.width,
        height: lin.height,
        pixels: lin
            .pixels
            .iter()
            .map(|c| Vec3::new(t(c.x), t(c.y), t(c.z)))
            .collect(),
    }
}
