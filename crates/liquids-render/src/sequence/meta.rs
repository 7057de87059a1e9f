//! What a sequence directory records: `meta.json` ([`RenderMeta`]), `thermal.json`
//! ([`ThermalMeta`]), `timing.json` ([`Timing`]), and what a render reports.

use super::config::RenderConfig;
use crate::camera::Camera;
use crate::thermal::{CalibrationBoard, ThermalConfig};
use liquids_sim::SimConfig;
use serde::{Deserialize, Serialize};

/// `meta.json` of a sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderMeta {
    /// Document format.
    pub format: String,
    /// Code that produced it.
    pub code_version: String,
    /// Simulation id.
    pub sim_id: String,
    /// The simulation's configuration (scene, solver, seed).
    pub sim_config: SimConfig,
    /// The render configuration.
    pub config: RenderConfig,
    /// Names of the textures used.
    pub textures: TextureNames,
    /// Frame rate (frames/s).
    pub fps: f64,
    /// Frames rendered, `[first, end)`; file names are the simulation's frame numbers.
    pub frames: [usize; 2],
    /// The camera.
    pub camera: Camera,
    /// What the label and depth images hold.
    pub legend: Legend,
}

impl RenderMeta {
    /// Reads the `meta.json` of the sequence directory `dir`.
    pub fn read(dir: &std::path::Path) -> crate::Result<RenderMeta> {
        let path = crate::sequence_dir::SequenceDir::new(dir).meta();
        let text = std::fs::read_to_string(&path).map_err(crate::io_err(&path))?;
        serde_json::from_str(&text).map_err(|source| crate::Error::Json { path, source })
    }
}

/// Texture names of a sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TextureNames {
    /// Source container.
    pub cup: String,
    /// Target container.
    pub bowl: String,
}

/// The label convention, written into every `meta.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Legend {
    /// Label image channels.
    pub labels: String,
    /// Depth image.
    pub depth: String,
}

impl Default for Legend {
    fn default() -> Self {
        Legend {
            labels:
                "RGBA PNG: R=255 where the cup covers the pixel centre, G the bowl, B the liquid \
                     (each rendered alone, hidden or not); A = the visible object: 0 background or \
                     table, 85 cup, 170 bowl, 255 liquid"
                    .into(),
            depth: "16-bit grey PNG: depth of the visible cup, bowl, liquid or table along the \
                    camera axis in millimetres; 0 where only the background is seen"
                .into(),
        }
    }
}

/// Seconds spent per stage, summed over the frames (not reproducible; `timing.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Frames rendered.
    pub frames: usize,
    /// Reading particles and the background frame.
    pub input_s: f64,
    /// Liquid surface reconstruction.
    pub mesh_s: f64,
    /// BVH builds.
    pub bvh_s: f64,
    /// Colour image.
    pub trace_s: f64,
    /// Label and depth images.
    pub labels_s: f64,
    /// PNG encoding and writing.
    pub png_s: f64,
    /// Liquid triangles, mean per frame.
    pub liquid_triangles: f64,
    /// Rayon threads.
    pub threads: usize,
    /// Wall time of the whole render.
    pub total_s: f64,
}

/// What a render did.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderReport {
    /// The sequence was already complete with this configuration: nothing was done.
    pub skipped: bool,
    /// Stage timings.
    pub timing: Timing,
    /// Why no preview.mp4 was made, if none was.
    pub preview_missing: Option<String>,
}

/// `thermal.json` of a sequence rendered with a thermal rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThermalMeta {
    /// The thermal camera.
    pub camera: Camera,
    /// Its settings.
    pub config: ThermalConfig,
    /// PNG value per kelvin.
    pub kelvin_scale: f32,
    /// The calibration board of `calibration/`.
    pub board: CalibrationBoard,
    /// The board's inner corners (row by row along x) in the colour image (pixels, the
    /// top-left corner of the image at (0, 0)), exact.
    pub board_corners_rgb: Vec<[f32; 2]>,
    /// The same corners in the thermal image, exact.
    pub board_corners_thermal: Vec<[f32; 2]>,
}

impl ThermalMeta {
    /// Reads the `thermal.json` of the sequence directory `dir`.
    pub fn read(dir: &std::path::Path) -> crate::Result<ThermalMeta> {
        let path = crate::sequence_dir::SequenceDir::new(dir).thermal_meta();
        let text = std::fs::read_to_string(&path).map_err(crate::io_err(&path))?;
        serde_json::from_str(&text).map_err(|source| crate::Error::Json { path, source })
    }

    /// Writes the `thermal.json` of the sequence directory `dir`.
    pub fn write(&self, dir: &std::path::Path) -> crate::Result<()> {
        let path = crate::sequence_dir::SequenceDir::new(dir).thermal_meta();
        let text = serde_json::to_string_pretty(self).map_err(|source| crate::Error::Json {
            path: path.clone(),
            source,
        })?;
        std::fs::write(&path, text).map_err(crate::io_err(&path))
    }
}
