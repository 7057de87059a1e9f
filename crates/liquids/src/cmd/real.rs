//! `liquids real calibrate|import|rig`: label real pouring video with a thermal camera.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use liquids_data::Part;
use liquids_real::calibrate::{calibrate, CalibrationConfig};
use liquids_real::import::{import, ImportConfig, Threshold};
use liquids_render::sequence::{parse_frames, parse_size};
use liquids_render::{RenderConfig, View};

use crate::names::names;

#[derive(Parser)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

/// Calibration settings shared by `calibrate` and `rig`.
#[derive(clap::Args)]
struct CalibArgs {
    /// Inner corners of the checkerboard, COLSxROWS (9 x 7 squares: 8x6).
    #[arg(long, default_value = "8x6")]
    board: String,
    /// Refuse a calibration whose RMS reprojection error exceeds this (RGB pixels).
    #[arg(long, default_value_t = 1.5)]
    max_error: f64,
    /// RANSAC inlier threshold (RGB pixels).
    #[arg(long, default_value_t = 3.0)]
    ransac_px: f64,
}

impl CalibArgs {
    fn config(&self) -> Result<CalibrationConfig> {
        let (c, r) = parse_size(&self.board).context("--board")?;
        Ok(CalibrationConfig {
            board: [c as usize, r as usize],
            max_error_px: self.max_error,
            ransac_px: self.ransac_px,
            ..Default::default()
        })
    }
}

/// Import settings shared by `import` and `rig`.
#[derive(clap::Args)]
struct ImportArgs {
    /// Hot-pixel threshold: auto (Otsu over the whole recording) or a value in the thermal
    /// images' units (centikelvin for 16-bit radiometric PNGs; videos are decoded to 16 bits,
    /// 8-bit ones scaled by 257).
    #[arg(long, default_value = "auto")]
    threshold: String,
    /// Radius of the morphological opening of the mask (RGB pixels; 0 = none).
    #[arg(long, default_value_t = 1)]
    open: usize,
    /// Remove blobs smaller than this (RGB pixels).
    #[arg(long, default_value_t = 12)]
    min_blob: usize,
}

#[derive(Subcommand)]
enum Command {
    /// Register the thermal camera to the RGB camera (a table-plane homography) from a
    /// heated checkerboard seen by both, or from clicked point pairs.
    Calibrate {
        /// The RGB image.
        #[arg(long)]
        rgb: PathBuf,
        /// The thermal image (8- or 16-bit grey).
        #[arg(long)]
        thermal: PathBuf,
        /// Point pairs instead of the board: CSV thermal_x,thermal_y,rgb_x,rgb_y (pixels,
        /// the top-left corner of the image at 0,0).
        #[arg(long)]
        points: Option<PathBuf>,
        #[command(flatten)]
        calib: CalibArgs,
        /// The calibration file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Import an RGB and a thermal recording as a labelled sequence of a dataset.
    Import {
        /// The RGB recording: a folder of frames or a video.
        #[arg(long)]
        rgb: PathBuf,
        /// The thermal recording: a folder of frames (8/16-bit grey) or a video.
        #[arg(long)]
        thermal: PathBuf,
        /// The calibration (from `liquids real calibrate`).
        #[arg(long)]
        calibration: PathBuf,
        /// Thermal frames ahead of the RGB ones (RGB frame i pairs with thermal i + OFFSET).
        #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
        offset: i64,
        /// Frame rate of an RGB folder (videos give their own).
        #[arg(long)]
        rgb_fps: Option<f64>,
        /// Frame rate of a thermal folder (default: the RGB rate).
        #[arg(long)]
        thermal_fps: Option<f64>,
        /// Pair recordings of different frame rates by nearest time.
        #[arg(long)]
        resample: bool,
        /// Timestamps of the RGB frames: a file of seconds, one per frame and line (or
        /// frame,time); with --thermal-times, frames pair by nearest timestamp.
        #[arg(long, requires = "thermal_times")]
        rgb_times: Option<PathBuf>,
        /// Timestamps of the thermal frames, on the same clock.
        #[arg(long, requires = "rgb_times")]
        thermal_times: Option<PathBuf>,
        /// Import only the overlap of recordings of different lengths.
        #[arg(long)]
        trim: bool,
        #[command(flatten)]
        import: ImportArgs,
        /// Recording id (default: the RGB recording's name).
        #[arg(long)]
        id: Option<String>,
        /// Its part in the detection experiments: train or test.
        #[arg(long, default_value = "test", value_parser = names(&Part::ALL, Part::name))]
        part: Part,
        /// Replace a recording of the same id.
        #[arg(long)]
        replace: bool,
        /// The dataset of real recordings (created if absent).
        #[arg(long)]
        out: PathBuf,
    },
    /// The synthetic rig: render a simulation with a colour and a thermal camera, calibrate,
    /// import, and compare the labels with the renderer's exact ones.
    Rig {
        /// The simulation directory.
        #[arg(long)]
        sim: PathBuf,
        /// Camera view (the table must be seen from above for the board: a `down` view).
        #[arg(long, default_value = "s-down-mid")]
        view: String,
        /// Image size WIDTHxHEIGHT of both cameras.
        #[arg(long, default_value = "400x300")]
        size: String,
        /// Frames A..B of the simulation.
        #[arg(long)]
        frames: Option<String>,
        /// Thermal camera offset to the right of the colour camera (m): a few mm for a
        /// beam-splitter rig (the default 0.003), centimetres for cameras side by side.
        #[arg(long, default_value_t = 0.003)]
        baseline: f32,
        /// Thermal image size WIDTHxHEIGHT.
        #[arg(long, default_value = "320x240")]
        thermal_size: String,
        #[command(flatten)]
        calib: CalibArgs,
        #[command(flatten)]
        import: ImportArgs,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
}

fn import_config(a: &ImportArgs) -> Result<ImportConfig> {
    Ok(ImportConfig {
        threshold: a.threshold.parse::<Threshold>().context("--threshold")?,
        open_px: a.open,
        min_blob_px: a.min_blob,
        ..Default::default()
    })
}

pub fn run(a: Args, quiet: bool) -> Result<()> {
    match a.command {
        Command::Calibrate {
            rgb,
            thermal,
            points,
            calib,
            out,
        } => {
            let c = calibrate(&rgb, &thermal, points.as_deref(), &calib.config()?)
                .context("calibrating")?;
            c.write(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            println!(
                "{}: {} pairs ({}), {} inliers, RMS reprojection error {:.3} px (max {:.3} px)",
                out.display(),
                c.points,
                c.source,
                c.inliers,
                c.rms_px,
                c.max_px
            );
        }
        Command::Import {
            rgb,
            thermal,
            calibration,
            offset,
            rgb_fps,
            thermal_fps,
            resample,
            rgb_times,
            thermal_times,
            trim,
            import: ia,
            id,
            part,
            replace,
            out,
        } => {
            let id = match id {
                Some(i) => i,
                None => rgb
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .context("--rgb has no name: give --id")?,
            };
            let cfg = ImportConfig {
                id,
                offset,
                rgb_fps,
                thermal_fps,
                resample,
                rgb_times,
                thermal_times,
                trim,
                part,
                replace,
                ..import_config(&ia)?
            };
            let r = import(&rgb, &thermal, &calibration, &out, &cfg, &mut |_, _| {})
                .with_context(|| format!("importing {} + {}", rgb.display(), thermal.display()))?;
            println!(
                "{}/sequences/{}: {} frames {}x{} in {:.2} s ({:.0} frames/s); threshold {:.1}; {:.2} % liquid; thermal covers {:.1} % of the image",
                out.display(),
                cfg.id,
                r.frames,
                r.size[0],
                r.size[1],
                r.seconds,
                r.frames_per_s,
                r.threshold,
                100.0 * r.liquid_fraction,
                100.0 * r.coverage
            );
        }
        Command::Rig {
            sim,
            view,
            size,
            frames,
            baseline,
            thermal_size,
            calib,
            import: ia,
            out,
        } => {
            let (width, height) = parse_size(&size).context("--size")?;
            let (tw, th) = parse_size(&thermal_size).context("--thermal-size")?;
            let frames = frames
                .as_deref()
                .map(parse_frames)
                .transpose()
                .context("--frames")?
                .map(|(a, b)| [a, b.unwrap_or(a + 1)]);
            let d = liquids_render::ThermalConfig::default();
            let thermal = liquids_render::ThermalConfig {
                offset_m: [baseline, d.offset_m[1], d.offset_m[2]],
                width: tw,
                height: th,
                ..d
            };
            let rc = RenderConfig {
                view: view.parse::<View>().context("--view")?,
                width,
                height,
                frames,
                thermal: Some(thermal),
                ..RenderConfig::default()
            };
            let ic = ImportConfig {
                id: "rig".into(),
                ..import_config(&ia)?
            };
            let r = liquids_real::rig::run_rig(&sim, &rc, &calib.config()?, &ic, &out, &mut |m| {
                if !quiet {
                    eprintln!("{m}")
                }
            })
            .with_context(|| format!("rig on {}", sim.display()))?;
            println!(
                "{}: calibration from {} corners, RMS {:.3} px; against the exact corners RMS {:.3} px, max {:.3} px; import {} frames at {:.0} frames/s; IoU with the exact visible liquid {:.4}",
                out.join("rig.json").display(),
                r.corners,
                r.calibration_rms_px,
                r.truth_rms_px,
                r.truth_max_px,
                r.frames,
                r.import.frames_per_s,
                r.iou
            );
        }
    }
    Ok(())
}
