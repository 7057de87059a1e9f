//! Writing a rendered frame: the colour, label, depth and thermal PNGs, the thermal rig's
//! files and the preview video.

use super::assets::SceneAssets;
use super::config::RenderConfig;
use super::meta::ThermalMeta;
use crate::camera::Camera;
use crate::sequence_dir::SequenceDir;
use crate::thermal::{self as thermal_cam, CalibrationBoard, ThermalConfig};
use crate::trace::{self, Object};
use crate::{io_err, Error, Result};
use image::{ImageBuffer, Luma, Rgb, Rgba};
use liquids_scene::FramePoses;
use std::path::Path;
use std::time::Instant;

/// A traced frame, to be written.
pub(super) struct Rendered {
    pub(super) k: usize,
    pub(super) rgb: Vec<[u8; 3]>,
    pub(super) labels: Vec<[u8; 4]>,
    pub(super) depth: Vec<u16>,
    /// The thermal camera's image (centikelvin), with a thermal rig.
    pub(super) thermal: Option<Vec<u16>>,
    /// Seconds: colour, labels (and thermal).
    pub(super) times: [f64; 2],
}

pub(super) fn write_rendered(dir: &Path, cfg: &RenderConfig, r: Rendered) -> Result<f64> {
    let t = Instant::now();
    if let (Some(img), Some(tc)) = (r.thermal, &cfg.thermal) {
        let p = SequenceDir::new(dir).thermal(r.k);
        save_png::<Luma<u16>>(&p, tc.width, tc.height, img)?;
    }
    write_frame(dir, r.k, cfg.width, cfg.height, r.rgb, r.labels, r.depth)?;
    Ok(t.elapsed().as_secs_f64())
}

/// Renders the rig's calibration pair (`calibration/rgb.png`, `calibration/thermal.png`: the
/// heated board on the empty table) and writes `thermal.json` and `thermal/`; returns the
/// thermal settings and camera for the frames.
pub(super) fn write_thermal_rig(
    dir: &Path,
    assets: &SceneAssets,
    poses: &FramePoses,
    camera: &Camera,
    t: &ThermalConfig,
    samples: &[(f32, f32)],
) -> Result<(ThermalConfig, Camera)> {
    let tcam = t.camera(camera);
    let board = CalibrationBoard::under(assets.scene.focus());
    let mut world = assets.world(poses, None, None);
    world.instances.retain(|i| i.object == Object::Table);
    world.instances.push(board.instance());
    let seq = SequenceDir::new(dir);
    let cal = seq.calibration();
    for d in [cal.clone(), seq.thermal_dir()] {
        std::fs::create_dir_all(&d).map_err(io_err(&d))?;
    }
    let rgb = trace::render_rgb(&world, camera, samples);
    save_png::<Rgb<u8>>(
        &cal.join("rgb.png"),
        camera.width,
        camera.height,
        rgb.into_flattened(),
    )?;
    let th = thermal_cam::render_thermal(&world, &tcam, t, Some(&board), u64::MAX);
    save_png::<Luma<u16>>(&cal.join("thermal.png"), tcam.width, tcam.height, th)?;
    let project = |c: &Camera| -> Vec<[f32; 2]> {
        board
            .inner_corners()
            .iter()
            .filter_map(|p| c.project(*p).map(|(x, y, _)| [x, y]))
            .collect()
    };
    let meta = ThermalMeta {
        camera: tcam,
        config: t.clone(),
        kelvin_scale: thermal_cam::KELVIN_SCALE,
        board,
        board_corners_rgb: project(camera),
        board_corners_thermal: project(&tcam),
    };
    meta.write(dir)?;
    Ok((t.clone(), tcam))
}

fn png_err(path: &Path) -> impl FnOnce(image::ImageError) -> Error + '_ {
    move |e| Error::Image {
        path: path.to_path_buf(),
        what: e.to_string(),
    }
}

fn save_png<P>(path: &Path, width: u32, height: u32, raw: Vec<P::Subpixel>) -> Result<()>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    let img: ImageBuffer<P, Vec<P::Subpixel>> = ImageBuffer::from_raw(width, height, raw)
        .ok_or_else(|| Error::Image {
            path: path.to_path_buf(),
            what: format!("pixel buffer does not match {width}x{height}"),
        })?;
    img.save(path).map_err(png_err(path))
}

/// Encodes and writes the three PNGs of frame `k` (in parallel).
pub fn write_frame(
    dir: &Path,
    k: usize,
    width: u32,
    height: u32,
    rgb: Vec<[u8; 3]>,
    labels: Vec<[u8; 4]>,
    depth: Vec<u16>,
) -> Result<()> {
    let d = SequenceDir::new(dir);
    let (rp, lp, dp) = (d.rgb(k), d.labels(k), d.depth(k));
    let (a, (b, c)) = rayon::join(
        || save_png::<Rgb<u8>>(&rp, width, height, rgb.into_flattened()),
        || {
            rayon::join(
                || save_png::<Rgba<u8>>(&lp, width, height, labels.into_flattened()),
                || save_png::<Luma<u16>>(&dp, width, height, depth),
            )
        },
    );
    a.and(b).and(c)
}

/// Encodes `dir/rgb/*.png` as `dir/preview.mp4` with ffmpeg; the reason when it cannot.
pub(super) fn make_preview(dir: &Path, fps: f64) -> std::result::Result<(), String> {
    let encoder = crate::video::VideoEncoder::default();
    if !encoder.available() {
        return Err("ffmpeg not available".into());
    }
    encoder
        .write_mp4(
            &SequenceDir::new(dir).rgb_dir(),
            fps,
            &SequenceDir::new(dir).preview(),
        )
        .map_err(|e| e.to_string())
}
