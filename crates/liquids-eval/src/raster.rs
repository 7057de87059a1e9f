//! A small anti-aliased rasteriser for figures: polylines of any width (round caps and joins,
//! coverage from the exact distance to each segment), rectangles with fractional edges, and
//! text in the embedded font (horizontal or turned 90 degrees). Coordinates are in pixels with
//! pixel `(i, j)` covering `[i, i + 1] x [j, j + 1]`, as in SVG. Colours blend in sRGB values,
//! like common SVG renderers.

use image::{Rgb, RgbImage};

use crate::font::font;

/// An 8-bit sRGB colour.
pub type Colour = [u8; 3];

/// Where a text's position lies along it (SVG's `text-anchor`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Anchor {
    /// At its start.
    Start,
    /// At its middle.
    Middle,
    /// At its end.
    End,
}

/// Blends `colour` over pixel `(x, y)` with opacity `alpha` (clipped to the image).
pub fn blend(img: &mut RgbImage, x: i64, y: i64, colour: Colour, alpha: f32) {
    if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 || alpha <= 0.0 {
        return;
    }
    let a = alpha.min(1.0);
    let p = img.get_pixel_mut(x as u32, y as u32);
    for (v, &c) in p.0.iter_mut().zip(&colour) {
        *v = (*v as f32 * (1.0 - a) + c as f32 * a)
            .round()
            .clamp(0.0, 255.0) as u8;
    }
}

/// Distance from `p` to the segment `a`-`b`.
fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (a[0] + t * dx - p[0], a[1] + t * dy - p[1]);
    (qx * qx + qy * qy).sqrt()
}

/// Strokes the polyline through `points` with `width` (round caps and joins), each pixel
/// blended once with its largest coverage over the segments.
pub fn polyline(img: &mut RgbImage, points: &[[f64; 2]], width: f64, colour: Colour) {
    if points.is_empty() || width <= 0.0 || img.width() == 0 || img.height() == 0 {
        return;
    }
    // Lines thinner than a pixel are drawn one pixel wide at proportionally lower opacity.
    let (half, opacity) = if width < 1.0 {
        (0.5, width)
    } else {
        (width / 2.0, 1.0)
    };
    let reach = half + 1.0;
    let (w, h) = (img.width() as i64, img.height() as i64);
    let bound = |v: f64, hi: i64| (v.floor() as i64).clamp(0, hi - 1);
    let xs = points.iter().map(|p| p[0]);
    let ys = points.iter().map(|p| p[1]);
    let x0 = bound(xs.clone().fold(f64::INFINITY, f64::min) - reach, w);
    let x1 = bound(xs.fold(f64::NEG_INFINITY, f64::max) + reach, w);
    let y0 = bound(ys.clone().fold(f64::INFINITY, f64::min) - reach, h);
    let y1 = bound(ys.fold(f64::NEG_INFINITY, f64::max) + reach, h);
    let bw = (x1 - x0 + 1) as usize;
    let mut cover = vec![0f32; bw * (y1 - y0 + 1) as usize];
    let single = [points[0], points[0]];
    let segs: Vec<&[[f64; 2]]> = if points.len() == 1 {
        vec![&single[..]]
    } else {
        points.windows(2).collect()
    };
    for s in segs {
        let (a, b) = (s[0], s[1]);
        let sx0 = bound(a[0].min(b[0]) - reach, w).max(x0);
        let sx1 = bound(a[0].max(b[0]) + reach, w).min(x1);
        let sy0 = bound(a[1].min(b[1]) - reach, h).max(y0);
        let sy1 = bound(a[1].max(b[1]) + reach, h).min(y1);
        for y in sy0..=sy1 {
            for x in sx0..=sx1 {
                let d = segment_distance([x as f64 + 0.5, y as f64 + 0.5], a, b);
                let c = ((half + 0.5 - d).clamp(0.0, 1.0) * opacity) as f32;
                let i = (y - y0) as usize * bw + (x - x0) as usize;
                cover[i] = cover[i].max(c);
            }
        }
    }
    for (i, &c) in cover.iter().enumerate() {
        blend(img, x0 + (i % bw) as i64, y0 + (i / bw) as i64, colour, c);
    }
}

/// Fills the rectangle `[x, x + w] x [y, y + h]`, edge pixels by their covered fraction.
pub fn fill_rect(img: &mut RgbImage, x: f64, y: f64, w: f64, h: f64, colour: Colour) {
    if w <= 0.0 || h <= 0.0 {
        return;
    }
    let overlap = |lo: f64, hi: f64, i: i64| (hi.min(i as f64 + 1.0) - lo.max(i as f64)).max(0.0);
    let (iw, ih) = (img.width() as i64, img.height() as i64);
    let (x0, x1) = ((x.floor() as i64).max(0), ((x + w).ceil() as i64).min(iw));
    let (y0, y1) = ((y.floor() as i64).max(0), ((y + h).ceil() as i64).min(ih));
    for py in y0..y1 {
        let fy = overlap(y, y + h, py);
        for px in x0..x1 {
            blend(img, px, py, colour, (fy * overlap(x, x + w, px)) as f32);
        }
    }
}

/// Draws `text` in the embedded font with its baseline through `(x, y)`, placed along the
/// baseline by `anchor`; `vertical` turns it 90 degrees counter-clockwise about `(x, y)` (it
/// reads upwards, like SVG's `rotate(-90 x y)`). Glyphs snap to whole pixels.
pub fn text(
    img: &mut RgbImage,
    x: f64,
    y: f64,
    text: &str,
    anchor: Anchor,
    vertical: bool,
    colour: Colour,
) {
    let f = font();
    let width = f.width(text);
    let mut pen = match anchor {
        Anchor::Start => 0.0,
        Anchor::Middle => -width / 2.0,
        Anchor::End => -width,
    };
    let (ox, oy) = (x.round() as i64, y.round() as i64);
    for c in text.chars() {
        let g = f.glyph(c);
        let gx = pen.round() as i64 + g.left as i64;
        for j in 0..g.height as i64 {
            for i in 0..g.width as i64 {
                let cov = g.coverage[(j * g.width as i64 + i) as usize];
                if cov == 0 {
                    continue;
                }
                // Local pixel (u, v) along and below the baseline.
                let (u, v) = (gx + i, g.top as i64 + j);
                let (px, py) = if vertical {
                    (ox + v, oy - u - 1)
                } else {
                    (ox + u, oy + v)
                };
                blend(img, px, py, colour, cov as f32 / 255.0);
            }
        }
        pen += g.advance;
    }
}

/// The pixel box `[x0, y0, x1, y1)` that [`text`] may ink for a horizontal text.
pub fn text_box(x: f64, y: f64, text: &str, anchor: Anchor) -> [i64; 4] {
    let f = font();
    let width = f.width(text);
    let start = match anchor {
        Anchor::Start => 0.0,
        Anchor::Middle => -width / 2.0,
        Anchor::End => -width,
    };
    let (ox, oy) = (x.round() as i64, y.round() as i64);
    [
        ox + start.floor() as i64 - 1,
        oy - f.ascent as i64,
        ox + (start + width).ceil() as i64 + 1,
        oy + f.descent as i64,
    ]
}

/// A white canvas.
pub fn canvas(width: u32, height: u32, background: Colour) -> RgbImage {
    RgbImage::from_pixel(width, height, Rgb(background))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inked(img: &RgbImage) -> Vec<(u32, u32)> {
        img.enumerate_pixels()
            .filter(|(_, _, p)| p.0 != [255, 255, 255])
            .map(|(x, y, _)| (x, y))
            .collect()
    }

    #[test]
    fn text_inks_pixels_only_inside_its_box_for_every_anchor() {
        for anchor in [Anchor::Start, Anchor::Middle, Anchor::End] {
            let mut img = canvas(120, 30, [255; 3]);
            text(&mut img, 60.0, 20.0, "Recall 0.5 gy", anchor, false, [0; 3]);
            let ink = inked(&img);
            assert!(ink.len() > 60, "{anchor:?}: {} pixels", ink.len());
            let [x0, y0, x1, y1] = text_box(60.0, 20.0, "Recall 0.5 gy", anchor);
            for (x, y) in ink {
                let (x, y) = (x as i64, y as i64);
                assert!(
                    x >= x0 && x < x1 && y >= y0 && y < y1,
                    "{anchor:?}: ({x}, {y})"
                );
            }
        }
    }

    #[test]
    fn vertical_text_is_the_horizontal_text_turned() {
        let mut h = canvas(80, 80, [255; 3]);
        let mut v = canvas(80, 80, [255; 3]);
        text(
            &mut h,
            40.0,
            40.0,
            "precision",
            Anchor::Middle,
            false,
            [0; 3],
        );
        text(
            &mut v,
            40.0,
            40.0,
            "precision",
            Anchor::Middle,
            true,
            [0; 3],
        );
        // Horizontal (u, v) -> vertical (40 + (v - 40), 40 - (u - 40) - 1).
        let mut turned: Vec<(u32, u32)> = inked(&h).into_iter().map(|(x, y)| (y, 79 - x)).collect();
        turned.sort();
        let mut got = inked(&v);
        got.sort();
        assert_eq!(turned, got);
    }

    #[test]
    fn a_polyline_passes_through_its_points_and_nowhere_far() {
        let mut img = canvas(40, 40, [255; 3]);
        let pts = [[5.5, 5.5], [30.5, 5.5], [30.5, 30.5]];
        polyline(&mut img, &pts, 2.0, [200, 0, 0]);
        // Through the corners and along both segments, fully red at the centre line.
        for (x, y) in [(5, 5), (18, 5), (30, 5), (30, 18), (30, 30)] {
            assert_eq!(img.get_pixel(x, y).0, [200, 0, 0], "({x}, {y})");
        }
        // Nothing more than a pixel and a half away from the line.
        for (x, y, p) in img.enumerate_pixels() {
            let d = segment_distance([x as f64 + 0.5, y as f64 + 0.5], pts[0], pts[1]).min(
                segment_distance([x as f64 + 0.5, y as f64 + 0.5], pts[1], pts[2]),
            );
            if d > 1.6 {
                assert_eq!(p.0, [255; 3], "({x}, {y}) at {d}");
            }
        }
        // A diagonal is anti-aliased: partly covered pixels beside it.
        let mut img = canvas(20, 20, [255; 3]);
        polyline(&mut img, &[[2.0, 3.0], [18.0, 11.0]], 1.0, [0; 3]);
        assert!(img.pixels().any(|p| p.0[0] > 0 && p.0[0] < 255));
    }

    #[test]
    fn a_fractional_rectangle_covers_its_edges_partly() {
        let mut img = canvas(10, 10, [255; 3]);
        fill_rect(&mut img, 2.5, 2.0, 3.0, 4.0, [0; 3]);
        assert_eq!(img.get_pixel(3, 3).0, [0; 3]);
        assert_eq!(img.get_pixel(2, 3).0, [128; 3]);
        assert_eq!(img.get_pixel(5, 3).0, [128; 3]);
        assert_eq!(img.get_pixel(6, 3).0, [255; 3]);
        assert_eq!(img.get_pixel(3, 6).0, [255; 3]);
    }
}
