//! What is behind the objects: an environment panorama (equirectangular, seen by every ray
//! that leaves the scene) and a moving background video shown on a plane behind the objects.
//!
//! Eight of each are built in, generated procedurally: the panoramas are rooms (walls, windows,
//! ceiling lamps, shelves, a floor); the videos are lab walls with people walking past at
//! different distances and speeds. Users may pass their own panorama (any image the `image`
//! crate reads) and their own video (a folder of images, or any file ffmpeg decodes).

use std::path::{Path, PathBuf};
use std::process::Command;

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::texture::{fbm, hash3};
use crate::{Error, Result};

/// Number of built-in panoramas and videos.
pub const BUILTIN: usize = 8;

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

/// Where a panorama or video comes from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// Built-in number 0..7.
    Builtin(usize),
    /// A user file (panorama: an image; video: a folder of images or a video file).
    Path(PathBuf),
}

impl Source {
    /// `"0"`..`"7"` is built in; anything else is a path, which must exist.
    pub fn parse(what: &'static str, s: &str) -> Result<Source> {
        if let Ok(k) = s.parse::<usize>() {
            if k < BUILTIN {
                return Ok(Source::Builtin(k));
            }
            return Err(Error::UnknownName {
                what,
                given: s.to_string(),
                valid: format!("0..{} (built in) or a path", BUILTIN - 1),
            });
        }
        let p = PathBuf::from(s);
        if !p.exists() {
            return Err(Error::Io {
                path: p,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!("{what} not found"),
                ),
            });
        }
        Ok(Source::Path(p))
    }
}

/// An environment panorama: an equirectangular image around the scene, `z` up; the image's
/// centre column looks along `+x`.
#[derive(Clone, Debug)]
pub struct Environment {
    image: Image,
    /// Mean colour of the upper hemisphere (the ambient light it gives).
    pub ambient: Vec3,
}

impl Environment {
    /// Loads or generates it.
    pub fn load(src: &Source) -> Result<Environment> {
        let image = match src {
            Source::Builtin(k) => builtin_panorama(*k, 1024, 512),
            Source::Path(p) => Image::open(p)?,
        };
        Ok(Environment::from_image(image))
    }

    /// From an equirectangular image.
    pub fn from_image(image: Image) -> Environment {
        let upper: Vec3 = image.pixels[..image.pixels.len() / 2].iter().copied().sum();
        let ambient = upper / (image.pixels.len() / 2).max(1) as f32;
        Environment { image, ambient }
    }

    /// The equirectangular image.
    pub fn image(&self) -> &Image {
        &self.image
    }

    /// The colour seen along unit direction `d`.
    pub fn lookup(&self, d: Vec3) -> Vec3 {
        let u = 0.5 + d.y.atan2(d.x) / std::f32::consts::TAU;
        let v = d.z.clamp(-1.0, 1.0).acos() / std::f32::consts::PI;
        self.image.sample(u, v, true)
    }
}

/// Palettes of the built-in rooms: wall, floor, ceiling, accent.
const ROOMS: [[Vec3; 4]; BUILTIN] = [
    [
        Vec3::new(0.85, 0.84, 0.80),
        Vec3::new(0.35, 0.30, 0.25),
        Vec3::new(0.95, 0.95, 0.95),
        Vec3::new(0.20, 0.35, 0.60),
    ],
    [
        Vec3::new(0.55, 0.65, 0.75),
        Vec3::new(0.25, 0.25, 0.28),
        Vec3::new(0.90, 0.90, 0.92),
        Vec3::new(0.80, 0.50, 0.20),
    ],
    [
        Vec3::new(0.75, 0.70, 0.55),
        Vec3::new(0.45, 0.28, 0.15),
        Vec3::new(0.85, 0.82, 0.75),
        Vec3::new(0.15, 0.45, 0.25),
    ],
    [
        Vec3::new(0.30, 0.32, 0.35),
        Vec3::new(0.15, 0.15, 0.15),
        Vec3::new(0.60, 0.60, 0.62),
        Vec3::new(0.90, 0.85, 0.30),
    ],
    [
        Vec3::new(0.92, 0.92, 0.92),
        Vec3::new(0.70, 0.70, 0.72),
        Vec3::new(1.00, 1.00, 1.00),
        Vec3::new(0.70, 0.10, 0.10),
    ],
    [
        Vec3::new(0.60, 0.45, 0.40),
        Vec3::new(0.30, 0.20, 0.18),
        Vec3::new(0.80, 0.75, 0.70),
        Vec3::new(0.20, 0.20, 0.50),
    ],
    [
        Vec3::new(0.45, 0.60, 0.45),
        Vec3::new(0.50, 0.45, 0.40),
        Vec3::new(0.88, 0.92, 0.88),
        Vec3::new(0.55, 0.20, 0.45),
    ],
    [
        Vec3::new(0.70, 0.75, 0.85),
        Vec3::new(0.20, 0.22, 0.30),
        Vec3::new(0.95, 0.97, 1.00),
        Vec3::new(0.95, 0.60, 0.60),
    ],
];

/// Built-in panorama `k`: a room with windows, lamps, shelves and posters.
pub fn builtin_panorama(k: usize, width: u32, height: u32) -> Image {
    let [wall, floor, ceiling, accent] = ROOMS[k % BUILTIN];
    let seed = k as f32 * 13.0;
    let mut pixels = Vec::with_capacity((width * height) as usize);
    for j in 0..height {
        for i in 0..width {
            let u = (i as f32 + 0.5) / width as f32; // azimuth fraction
            let v = (j as f32 + 0.5) / height as f32; // polar fraction
            let elev = (0.5 - v) * std::f32::consts::PI; // -pi/2..pi/2
            let c = if elev > 0.55 {
                // Ceiling with lamp panels.
                let cell = ((u * 6.0).floor(), (elev * 8.0).floor());
                let lamp = hash3(Vec3::new(cell.0, cell.1, seed)) > 0.6
                    && (u * 6.0).fract() > 0.2
                    && (u * 6.0).fract() < 0.8;
                if lamp {
                    Vec3::splat(1.0)
                } else {
                    ceiling * (0.85 + 0.1 * fbm(Vec3::new(u * 40.0, elev * 20.0, seed)))
                }
            } else if elev < -0.25 {
                // Floor tiles.
                let (a, b) = ((u * 48.0).floor() as i32, ((-elev) * 20.0).floor() as i32);
                let tile = if (a + b).rem_euclid(2) == 0 {
                    1.0
                } else {
                    0.85
                };
                floor * tile * (0.9 + 0.1 * fbm(Vec3::new(u * 90.0, elev * 60.0, seed)))
            } else {
                // Walls: windows, shelves, posters, a skirting board.
                let col = (u * 16.0).floor();
                let f = (u * 16.0).fract();
                let h = hash3(Vec3::new(col, seed, 1.0));
                let mut c = wall * (0.9 + 0.1 * fbm(Vec3::new(u * 60.0, elev * 30.0, seed)));
                if elev < -0.2 {
                    c = wall * 0.4;
                } else if h > 0.75 && (0.1..0.9).contains(&f) && (0.0..0.45).contains(&elev) {
                    // Window: bright sky with mullions.
                    let mull = (f * 3.0).fract() < 0.06 || (elev * 9.0).fract() < 0.06;
                    c = if mull {
                        wall * 0.5
                    } else {
                        Vec3::new(0.75, 0.85, 1.0)
                    };
                } else if h > 0.5 && (0.15..0.85).contains(&f) && (-0.1..0.3).contains(&elev) {
                    // Shelf with boxes.
                    let shelf = (elev * 12.0).fract() < 0.12;
                    let item = hash3(Vec3::new((u * 120.0).floor(), (elev * 12.0).floor(), seed));
                    c = if shelf {
                        accent * 0.3
                    } else {
                        accent.lerp(Vec3::splat(item), 0.6) * 0.8
                    };
                } else if h > 0.35 && (0.3..0.7).contains(&f) && (0.1..0.3).contains(&elev) {
                    c = accent; // poster
                }
                c
            };
            pixels.push(c.clamp(Vec3::ZERO, Vec3::ONE));
        }
    }
    Image {
        width,
        height,
        pixels,
    }
}

/// Size of the built-in videos' frames (pixels).
pub const VIDEO_SIZE: (u32, u32) = (320, 240);

/// A moving background: one image per rendered frame.
#[derive(Debug)]
pub enum Video {
    /// Built-in video `k`, generated frame by frame.
    Builtin(usize),
    /// Image files in name order, looped.
    Folder(Vec<PathBuf>),
    /// Frames decoded by ffmpeg (the first ones needed), looped.
    Decoded(Vec<Image>),
}

impl Video {
    /// Opens it; a video file is decoded (its first `frames` frames, scaled to
    /// [`VIDEO_SIZE`]) by ffmpeg.
    pub fn open(src: &Source, frames: usize) -> Result<Video> {
        match src {
            Source::Builtin(k) => Ok(Video::Builtin(*k)),
            Source::Path(p) if p.is_dir() => {
                let mut files: Vec<PathBuf> = std::fs::read_dir(p)
                    .map_err(|source| Error::Io {
                        path: p.clone(),
                        source,
                    })?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|f| {
                        f.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                            matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
                        })
                    })
                    .collect();
                files.sort();
                if files.is_empty() {
                    return Err(Error::Image {
                        path: p.clone(),
                        what: "no .png or .jpg frames in this folder".into(),
                    });
                }
                // Decode the first now so a bad folder fails before any rendering.
                Image::open(&files[0])?;
                Ok(Video::Folder(files))
            }
            Source::Path(p) => decode_with_ffmpeg(p, frames).map(Video::Decoded),
        }
    }

    /// The image shown at rendered frame `k` (at `fps` frames per second).
    pub fn frame(&self, k: usize, fps: f32) -> Result<Image> {
        match self {
            Video::Builtin(b) => Ok(builtin_video_frame(*b, k as f32 / fps, VIDEO_SIZE)),
            Video::Folder(files) => Image::open(&files[k % files.len()]),
            Video::Decoded(frames) => Ok(frames[k % frames.len()].clone()),
        }
    }
}

fn decode_with_ffmpeg(path: &Path, frames: usize) -> Result<Vec<Image>> {
    let (w, h) = VIDEO_SIZE;
    let bad = |what: String| Error::Image {
        path: path.to_path_buf(),
        what,
    };
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-i"])
        .arg(path)
        .args(["-frames:v", &frames.max(1).to_string()])
        .args(["-vf", &format!("scale={w}:{h}"), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .output()
        .map_err(|e| bad(format!("cannot run ffmpeg to decode this video ({e}); install ffmpeg or pass a folder of images")))?;
    let n = (w * h * 3) as usize;
    if !out.status.success() || out.stdout.len() < n {
        let msg = String::from_utf8_lossy(&out.stderr);
        return Err(bad(format!("ffmpeg could not decode it: {}", msg.trim())));
    }
    Ok(out
        .stdout
        .chunks_exact(n)
        .map(|c| Image {
            width: w,
            height: h,
            pixels: c
                .chunks_exact(3)
                .map(|p| Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) / 255.0)
                .collect(),
        })
        .collect())
}

/// One person walking past: lane depth, speed, phase and clothes.
struct Walker {
    /// Scale (nearer people are bigger), 0.5..1.
    scale: f32,
    /// Horizontal speed (image widths per second, signed).
    speed: f32,
    /// Horizontal position at t = 0 (image widths).
    phase: f32,
    shirt: Vec3,
    trousers: Vec3,
    skin: Vec3,
}

/// Built-in video `k` at time `t` (s): a textured lab wall with people walking past.
pub fn builtin_video_frame(k: usize, t: f32, (width, height): (u32, u32)) -> Image {
    let [wall, floor, _, accent] = ROOMS[(k + 3) % BUILTIN];
    let seed = 100.0 + k as f32 * 7.0;
    let walkers: Vec<Walker> = (0..4 + k % 3)
        .map(|i| {
            let r = |c: f32| hash3(Vec3::new(i as f32, c, seed));
            let dir = if r(1.0) > 0.5 { 1.0 } else { -1.0 };
            Walker {
                scale: 0.55 + 0.45 * r(2.0),
                speed: dir * (0.08 + 0.17 * r(3.0)),
                phase: r(4.0) * 1.6,
                shirt: Vec3::new(r(5.0), r(6.0), r(7.0)),
                trousers: Vec3::new(r(8.0), r(9.0), r(10.0)) * 0.5,
                skin: Vec3::new(0.85, 0.65, 0.5).lerp(Vec3::new(0.35, 0.22, 0.15), r(11.0)),
            }
        })
        .collect();
    let mut pixels = Vec::with_capacity((width * height) as usize);
    let aspect = width as f32 / height as f32;
    for j in 0..height {
        for i in 0..width {
            let x = (i as f32 + 0.5) / height as f32; // 0..aspect
            let y = 1.0 - (j as f32 + 0.5) / height as f32; // 0 bottom .. 1 top
                                                            // The wall: one of several finishes, then a floor strip.
            let mut c = if y < 0.18 {
                floor * (0.85 + 0.15 * fbm(Vec3::new(x * 30.0, y * 30.0, seed)))
            } else {
                match k % 4 {
                    0 => {
                        // Bricks.
                        let row = (y * 18.0).floor();
                        let off = if row as i32 % 2 == 0 { 0.0 } else { 0.5 };
                        let bx = (x * 8.0 + off).fract();
                        let by = (y * 18.0).fract();
                        if bx < 0.06 || by < 0.1 {
                            Vec3::splat(0.75)
                        } else {
                            wall * (0.8
                                + 0.25 * hash3(Vec3::new((x * 8.0 + off).floor(), row, seed)))
                        }
                    }
                    1 => {
                        // Whiteboard and cabinets.
                        if (0.45..0.85).contains(&y) && (0.2..aspect * 0.6).contains(&x) {
                            let ink = (x * 40.0 + (y * 23.0).sin() * 3.0).sin() > 0.97;
                            if ink {
                                accent
                            } else {
                                Vec3::splat(0.95)
                            }
                        } else if y < 0.4 {
                            let door = (x * 5.0).fract() < 0.03;
                            if door {
                                wall * 0.5
                            } else {
                                wall * 0.9
                            }
                        } else {
                            wall
                        }
                    }
                    2 => {
                        // Shelves of equipment.
                        let shelf = (y * 5.0).fract() < 0.08;
                        let item = hash3(Vec3::new((x * 25.0).floor(), (y * 5.0).floor(), seed));
                        if shelf {
                            Vec3::splat(0.3)
                        } else if item > 0.45 {
                            accent.lerp(Vec3::splat(item), 0.5)
                        } else {
                            wall * 0.7
                        }
                    }
                    _ => {
                        // Plaster with posters.
                        let px = (x * 2.5).floor();
                        let inside = (x * 2.5).fract() > 0.25
                            && (x * 2.5).fract() < 0.75
                            && (0.5..0.8).contains(&y);
                        if inside && hash3(Vec3::new(px, 3.0, seed)) > 0.3 {
                            Vec3::new(
                                hash3(Vec3::new(px, 4.0, seed)),
                                hash3(Vec3::new(px, 5.0, seed)),
                                0.5,
                            )
                        } else {
                            wall * (0.85 + 0.15 * fbm(Vec3::new(x * 12.0, y * 12.0, seed)))
                        }
                    }
                }
            };
            // People, far ones first.
            for w in &walkers {
                let cx = (w.phase + w.speed * t).rem_euclid(aspect + 0.6) - 0.3;
                let s = w.scale;
                let base = 0.12 * (1.0 - s);
                let step = (t * 6.0 * w.speed.abs() / 0.15 + w.phase * 10.0).sin();
                let bob = 0.01 * step.abs() * s;
                let (dx, dy) = (x - cx, y - base - bob);
                let head = (dx * dx + (dy - 0.78 * s).powi(2)).sqrt() < 0.065 * s;
                let body = dx.abs() < 0.1 * s && (0.42 * s..0.7 * s).contains(&dy);
                let leg_sep = 0.04 * s * step;
                let legs = (0.0..0.42 * s).contains(&dy)
                    && ((dx - leg_sep).abs() < 0.035 * s || (dx + leg_sep).abs() < 0.035 * s);
                let arm_swing = 0.05 * s * step;
                let arms = (0.45 * s..0.68 * s).contains(&dy)
                    && ((dx - 0.12 * s - arm_swing * (0.68 * s - dy) / s).abs() < 0.025 * s
                        || (dx + 0.12 * s + arm_swing * (0.68 * s - dy) / s).abs() < 0.025 * s);
                if head {
                    c = w.skin;
                } else if body || arms {
                    c = w.shirt;
                } else if legs {
                    c = w.trousers;
                }
            }
            pixels.push(c.clamp(Vec3::ZERO, Vec3::ONE));
        }
    }
    Image {
        width,
        height,
        pixels,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_videos_move_and_differ() {
        for k in 0..BUILTIN {
            let a = builtin_video_frame(k, 0.0, (160, 120));
            let b = builtin_video_frame(k, 1.0, (160, 120));
            let changed = a
                .pixels
                .iter()
                .zip(&b.pixels)
                .filter(|(p, q)| (**p - **q).length() > 0.05)
                .count();
            assert!(
                changed > 200,
                "video {k} moved only {changed} pixels in 1 s"
            );
            if k > 0 {
                let prev = builtin_video_frame(k - 1, 0.0, (160, 120));
                assert!((prev.mean() - a.mean()).length() > 0.01 || prev.pixels != a.pixels);
            }
        }
    }

    #[test]
    fn panoramas_wrap_and_differ() {
        let means: Vec<Vec3> = (0..BUILTIN)
            .map(|k| builtin_panorama(k, 128, 64).mean())
            .collect();
        for i in 0..BUILTIN {
            for j in i + 1..BUILTIN {
                assert!((means[i] - means[j]).length() > 0.02, "{i} {j}");
            }
        }
        let e = Environment::from_image(builtin_panorama(0, 128, 64));
        // -x direction is the seam: both sides agree.
        let a = e.lookup(Vec3::new(-1.0, 1e-4, 0.0));
        let b = e.lookup(Vec3::new(-1.0, -1e-4, 0.0));
        assert!((a - b).length() < 0.2);
    }

    #[test]
    fn bad_sources_are_named() {
        assert!(matches!(
            Source::parse("background", "3").unwrap(),
            Source::Builtin(3)
        ));
        let e = Source::parse("background", "9").unwrap_err().to_string();
        assert!(e.contains("'9'"), "{e}");
        let e = Source::parse("background", "/no/such/video.mp4")
            .unwrap_err()
            .to_string();
        assert!(e.contains("/no/such/video.mp4"), "{e}");
    }
}
