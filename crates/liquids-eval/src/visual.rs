//! Pictures of predictions: a perceptual colour map (viridis), liquid-probability heatmaps and
//! truth masks overlaid on the input, side-by-side panels, and videos of frame folders (H.264
//! MP4 through the `ffmpeg` program when it exists, else the PNG frames kept in a folder).

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::raster::Colour;
use crate::Result;

/// Viridis (matplotlib's, CC0) at 17 of its 256 entries: (entry, colour); linear in between.
const VIRIDIS: [(u8, Colour); 17] = [
    (0, [68, 1, 84]),
    (16, [72, 24, 106]),
    (32, [71, 45, 123]),
    (48, [66, 64, 134]),
    (64, [59, 82, 139]),
    (80, [51, 99, 141]),
    (96, [44, 114, 142]),
    (112, [38, 130, 142]),
    (128, [33, 145, 140]),
    (144, [31, 160, 136]),
    (160, [40, 174, 128]),
    (176, [63, 188, 115]),
    (192, [94, 201, 98]),
    (208, [132, 212, 75]),
    (224, [173, 220, 48]),
    (240, [216, 226, 25]),
    (255, [253, 231, 37]),
];

/// Opacity of a heatmap where the probability is 1 (proportional below).
pub const HEATMAP_OPACITY: f32 = 0.85;

/// Opacity of a mask overlay.
pub const MASK_OPACITY: f32 = 0.6;

/// The colour of ground-truth liquid in overlays (a bright cyan: unlike the rendered
/// objects' usual colours, and in its own column, apart from the heatmaps).
pub const TRUTH_COLOUR: Colour = [0, 230, 255];

/// Viridis at `v` in `[0, 1]` (clamped; NaN as 0): dark violet through teal to yellow, its
/// lightness rising monotonically.
pub fn colormap(v: f32) -> Colour {
    let t = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) } * 255.0;
    let k = VIRIDIS
        .windows(2)
        .position(|w| t <= w[1].0 as f32)
        .unwrap_or(VIRIDIS.len() - 2);
    let ((a, ca), (b, cb)) = (VIRIDIS[k], VIRIDIS[k + 1]);
    let f = (t - a as f32) / (b as f32 - a as f32);
    std::array::from_fn(|i| (ca[i] as f32 + f * (cb[i] as f32 - ca[i] as f32)).round() as u8)
}

fn mix(p: &mut Rgb<u8>, c: Colour, a: f32) {
    for (v, &c) in p.0.iter_mut().zip(&c) {
        *v = (*v as f32 * (1.0 - a) + c as f32 * a).round() as u8;
    }
}

/// `rgb` with the probabilities `prob` (row-major, the image's size) overlaid in
/// [`colormap`] colours, opacity proportional to the probability (up to
/// [`HEATMAP_OPACITY`]).
///
/// # Panics
/// If `prob` does not have one value per pixel.
pub fn heatmap_overlay(rgb: &RgbImage, prob: &[f32]) -> RgbImage {
    assert_eq!(prob.len(), (rgb.width() * rgb.height()) as usize);
    let mut out = rgb.clone();
    for (p, &v) in out.pixels_mut().zip(prob) {
        let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
        mix(p, colormap(v), v * HEATMAP_OPACITY);
    }
    out
}

/// `rgb` with `colour` blended (at [`MASK_OPACITY`]) where `mask` (row-major) is set.
///
/// # Panics
/// If `mask` does not have one value per pixel.
pub fn mask_overlay(rgb: &RgbImage, mask: &[bool], colour: Colour) -> RgbImage {
    assert_eq!(mask.len(), (rgb.width() * rgb.height()) as usize);
    let mut out = rgb.clone();
    for (p, &m) in out.pixels_mut().zip(mask) {
        if m {
            mix(p, colour, MASK_OPACITY);
        }
    }
    out
}

/// The images left to right, top-aligned, on black where one is shorter than the tallest.
pub fn side_by_side(images: &[RgbImage]) -> RgbImage {
    let w = images.iter().map(|i| i.width()).sum();
    let h = images.iter().map(|i| i.height()).max().unwrap_or(0);
    let mut out = RgbImage::new(w, h);
    let mut x = 0;
    for i in images {
        image::imageops::replace(&mut out, i, x as i64, 0);
        x += i.width();
    }
    out
}

/// A `w x h` map (row-major) resampled bilinearly (pixel centres aligned) to `tw x th`.
pub fn resize_map(v: &[f32], (w, h): (usize, usize), (tw, th): (usize, usize)) -> Vec<f32> {
    assert_eq!(v.len(), w * h);
    if (w, h) == (tw, th) {
        return v.to_vec();
    }
    let axis = |i: usize, n: usize, src: usize| {
        let s = ((i as f64 + 0.5) * src as f64 / n as f64 - 0.5).clamp(0.0, (src - 1) as f64);
        let i0 = s.floor() as usize;
        (i0, (i0 + 1).min(src - 1), (s - i0 as f64) as f32)
    };
    let mut out = Vec::with_capacity(tw * th);
    for y in 0..th {
        let (y0, y1, fy) = axis(y, th, h);
        for x in 0..tw {
            let (x0, x1, fx) = axis(x, tw, w);
            let top = v[y0 * w + x0] * (1.0 - fx) + v[y0 * w + x1] * fx;
            let bottom = v[y1 * w + x0] * (1.0 - fx) + v[y1 * w + x1] * fx;
            out.push(top * (1.0 - fy) + bottom * fy);
        }
    }
    out
}

/// A `w x h` mask resampled (nearest pixel centre, like the dataset reader) to `tw x th`.
pub fn resize_mask(m: &[bool], (w, h): (usize, usize), (tw, th): (usize, usize)) -> Vec<bool> {
    assert_eq!(m.len(), w * h);
    let near = |i: usize, n: usize, src: usize| ((i * 2 + 1) * src / (n * 2)).min(src - 1);
    (0..th)
        .flat_map(|y| (0..tw).map(move |x| (x, y)))
        .map(|(x, y)| m[near(y, th, h) * w + near(x, tw, w)])
        .collect()
}

/// Writes `img` as a PNG at `path`, atomically.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    crate::write_png_with(path, |w| img.write_to(w, image::ImageFormat::Png))
}

pub use liquids_render::video::{VideoEncoder, VideoOutput};

/// [`VideoEncoder::encode`] with `ffmpeg` from the `PATH`.
pub fn encode_video(frames_dir: &Path, fps: u32, out: &Path) -> Result<VideoOutput> {
    Ok(VideoEncoder::default().encode(frames_dir, fps, out)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn luminance(c: Colour) -> f64 {
        // Relative luminance of sRGB.
        let lin = |v: u8| {
            let v = v as f64 / 255.0;
            if v <= 0.04045 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        };
        0.2126 * lin(c[0]) + 0.7152 * lin(c[1]) + 0.0722 * lin(c[2])
    }

    #[test]
    fn the_colormap_rises_monotonically_in_luminance() {
        let lums: Vec<f64> = (0..=100)
            .map(|i| luminance(colormap(i as f32 / 100.0)))
            .collect();
        assert!(lums.windows(2).all(|w| w[1] > w[0]), "{lums:?}");
        assert_eq!(colormap(0.0), [68, 1, 84]);
        assert_eq!(colormap(1.0), [253, 231, 37]);
        assert_eq!(colormap(f32::NAN), colormap(-3.0));
        assert_eq!(colormap(7.0), colormap(1.0));
    }

    #[test]
    fn overlays_leave_zero_probability_and_unmasked_pixels_alone() {
        let rgb = RgbImage::from_pixel(3, 2, Rgb([10, 20, 30]));
        let heat = heatmap_overlay(&rgb, &[0.0, 0.5, 1.0, 0.0, 0.0, 0.0]);
        assert_eq!(heat.get_pixel(0, 0).0, [10, 20, 30]);
        assert_ne!(heat.get_pixel(1, 0).0, [10, 20, 30]);
        // At p = 1 mostly the colour map's top.
        assert!(heat.get_pixel(2, 0).0[1] > 180);
        let m = mask_overlay(
            &rgb,
            &[true, false, false, false, false, false],
            TRUTH_COLOUR,
        );
        assert_eq!(m.get_pixel(1, 0).0, [10, 20, 30]);
        assert!(m.get_pixel(0, 0).0[2] > 150);
    }

    #[test]
    fn side_by_side_sums_widths_and_takes_the_tallest() {
        let a = RgbImage::from_pixel(3, 2, Rgb([1, 1, 1]));
        let b = RgbImage::from_pixel(5, 4, Rgb([2, 2, 2]));
        let s = side_by_side(&[a.clone(), b, a]);
        assert_eq!(s.dimensions(), (11, 4));
        assert_eq!(s.get_pixel(4, 3).0, [2; 3]);
        assert_eq!(s.get_pixel(9, 1).0, [1; 3]);
        assert_eq!(s.get_pixel(9, 3).0, [0; 3]);
        assert_eq!(side_by_side(&[]).dimensions(), (0, 0));
    }

    #[test]
    fn resizing_keeps_constant_maps_and_nearest_masks() {
        assert_eq!(resize_map(&[0.5; 6], (3, 2), (7, 5)), vec![0.5; 35]);
        let r = resize_map(&[0.0, 1.0], (2, 1), (4, 1));
        assert_eq!(r, vec![0.0, 0.25, 0.75, 1.0]);
        assert_eq!(
            resize_mask(&[true, false], (2, 1), (4, 2)),
            [true, true, false, false, true, true, false, false]
        );
    }
}
