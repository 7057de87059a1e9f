//! What is behind the objects: an environment panorama (equirectangular, seen by every ray
//! that leaves the scene) and a moving background shown on a plane behind the objects.
//!
//! Built in are eight procedural panoramas and videos (rooms with windows, lamps and shelves;
//! lab walls with people walking past; [`procedural`]) and eight real HDR panoramas
//! ([`photo`]), each also a photographic background ([`backdrop`]). Users may pass their own
//! panorama (OpenEXR, Radiance `.hdr`, PNG or JPEG; [`hdr`]) and their own video (a folder of
//! images, or any file ffmpeg decodes).
//!
//! The files depend one way: `image` <- `hdr`, `procedural` <- `environment` <- `backdrop`
//! <- this module (`Source`, `Video`); `photo` and `source` name the built-ins.

pub mod backdrop;
pub mod environment;
pub mod hdr;
pub mod image;
pub mod photo;
pub mod procedural;
pub mod source;

use std::path::{Path, PathBuf};

use glam::Vec3;

pub use self::backdrop::PhotoBackdrop;
pub use self::environment::{Environment, PanoramaOptions, DEFAULT_EXPOSURE_EV};
pub use self::image::Image;
pub use self::photo::Photo;
pub use self::procedural::{builtin_panorama, builtin_video_frame, BUILTIN, VIDEO_SIZE};
pub use self::source::{Builtin, Source};
use crate::camera::Camera;
use crate::Result;

/// Distance of the background plane behind the focus, along the camera axis (m).
pub const PLANE_BEHIND: f32 = 0.35;

/// A moving background: one image per rendered frame.
#[derive(Debug)]
pub enum Video {
    /// Built-in video `k`, generated frame by frame.
    Builtin(usize),
    /// Image files in name order, looped.
    Folder(Vec<PathBuf>),
    /// Frames decoded by ffmpeg (the first ones needed), looped.
    Decoded(Vec<Image>),
    /// A real panorama as the camera sees it, panning, with people passing.
    Photo(Box<PhotoBackdrop>),
}

impl Video {
    /// Opens it for `camera` aimed at `focus`; a video file is decoded (its first `frames`
    /// frames, scaled to [`VIDEO_SIZE`]) by ffmpeg; a real panorama is shown on the plane
    /// [`PLANE_BEHIND`] beyond the focus: the scene's environment `scene_env` (loaded from
    /// `scene_env.0`) when it is that panorama, else read with `opts`.
    pub fn open(
        src: &Source,
        frames: usize,
        camera: &Camera,
        focus: Vec3,
        scene_env: (&Source, &Environment),
        opts: &PanoramaOptions,
    ) -> Result<Video> {
        match src {
            Source::Builtin(k) => Ok(Video::Builtin(*k)),
            Source::Photo(p) => {
                let loaded;
                let env = if scene_env.0 == src {
                    scene_env.1
                } else {
                    loaded = Environment::load(src, opts)?;
                    &loaded
                };
                Ok(Video::Photo(Box::new(PhotoBackdrop::new(
                    *p,
                    env,
                    camera,
                    focus,
                    PLANE_BEHIND,
                ))))
            }
            Source::Path(p) if p.is_dir() => {
                let files = crate::video::list_frames(p)?;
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
            Video::Photo(b) => Ok(b.frame(k as f32 / fps)),
        }
    }

    /// The environment's turn about `+z` at rendered frame `k` (radians): a photographic
    /// background pans, and the environment turns with it; other backgrounds do not.
    pub fn yaw(&self, k: usize, fps: f32) -> f32 {
        match self {
            Video::Photo(b) => b.yaw(k as f32 / fps),
            _ => 0.0,
        }
    }
}

/// The first `frames` frames of the video `path`, scaled to [`VIDEO_SIZE`].
fn decode_with_ffmpeg(path: &Path, frames: usize) -> Result<Vec<Image>> {
    let (w, h) = VIDEO_SIZE;
    let decoded = crate::video::Decoder::new(path)
        .frames(frames)
        .size(w, h)
        .to_memory()?;
    Ok(decoded
        .into_iter()
        .map(|f| Image {
            width: w,
            height: h,
            pixels: f
                .chunks_exact(3)
                .map(|p| Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) / 255.0)
                .collect(),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pixels whose colours differ by more than 0.05.
    fn differing(a: &Image, b: &Image) -> usize {
        a.pixels
            .iter()
            .zip(&b.pixels)
            .filter(|(p, q)| (**p - **q).length() > 0.05)
            .count()
    }

    #[test]
    fn builtin_videos_move_and_differ() {
        for k in 0..BUILTIN {
            let a = builtin_video_frame(k, 0.0, (160, 120));
            let changed = differing(&a, &builtin_video_frame(k, 1.0, (160, 120)));
            assert!(
                changed > 200,
                "video {k} moved only {changed} pixels in 1 s"
            );
            // Each video is a different scene: most pixels differ from every other video's.
            for j in 0..k {
                let differ = differing(&a, &builtin_video_frame(j, 0.0, (160, 120)));
                assert!(
                    differ > a.pixels.len() / 2,
                    "videos {j} and {k} differ in only {differ} pixels"
                );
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
