//! The synthetic rig: a simulated pour rendered by the colour camera and by a thermal camera
//! beside it ([`liquids_render::thermal`]), then calibrated and imported exactly as a real
//! recording, and compared with the renderer's exact labels. It tests the whole real-video
//! path against ground truth.
//!
//! `OUT/render/` (the rendered sequence, with `thermal/` and `calibration/`),
//! `OUT/calibration.json`, `OUT/dataset/` (the import), `OUT/rig.json` (the figures).

use std::path::Path;

use liquids_render::sequence::ThermalMeta;
use liquids_render::{render_sequence, RenderConfig, SequenceDir};
use serde::{Deserialize, Serialize};

use crate::calibrate::{calibrate, CalibrationConfig};
use crate::homography::{errors, Point};
use crate::import::{import, label_iou, ImportConfig, ImportReport};
use crate::{Error, Result};

/// The figures of a rig run (`rig.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RigReport {
    /// The render settings (the thermal camera's included).
    pub render: RenderConfig,
    /// Checkerboard corners used.
    pub corners: usize,
    /// RMS reprojection error of the calibration's inliers (RGB px).
    pub calibration_rms_px: f64,
    /// The estimated homography against the exact one: RMS and largest error over the
    /// board's exact corner positions (RGB px).
    pub truth_rms_px: f64,
    /// Largest error against the exact corners (RGB px).
    pub truth_max_px: f64,
    /// Intersection over union of the imported liquid labels and the renderer's exact visible
    /// liquid, summed over the sequence.
    pub iou: f64,
    /// Frames compared.
    pub frames: usize,
    /// Wall time of the render (s).
    pub render_s: f64,
    /// The import's report.
    pub import: ImportReport,
}

/// Renders `sim_dir` with `render` (its `thermal` set to the default camera when absent),
/// calibrates, imports and compares, into `out`.
pub fn run_rig(
    sim_dir: &Path,
    render: &RenderConfig,
    calib: &CalibrationConfig,
    import_cfg: &ImportConfig,
    out: &Path,
    progress: &mut dyn FnMut(&str),
) -> Result<RigReport> {
    let mut rc = render.clone();
    rc.thermal.get_or_insert_with(Default::default);
    let seq = out.join("render");
    progress("rendering the colour and thermal cameras");
    let t = std::time::Instant::now();
    render_sequence(sim_dir, &seq, &rc, &mut |_, _| {}).map_err(|e| Error::File {
        path: seq.clone(),
        what: format!("rendering {}: {e}", sim_dir.display()),
    })?;
    let render_s = t.elapsed().as_secs_f64();
    progress("calibrating from the board");
    let cal = calibrate(
        &SequenceDir::new(&seq).calibration().join("rgb.png"),
        &SequenceDir::new(&seq).calibration().join("thermal.png"),
        None,
        calib,
    )?;
    let cal_path = out.join("calibration.json");
    cal.write(&cal_path)?;
    // Against the exact corners.
    let tm = ThermalMeta::read(&seq).map_err(|e| Error::File {
        path: SequenceDir::new(&seq).thermal_meta(),
        what: e.to_string(),
    })?;
    let to_p =
        |v: &[[f32; 2]]| -> Vec<Point> { v.iter().map(|p| [p[0] as f64, p[1] as f64]).collect() };
    let e = errors(
        &cal.thermal_to_rgb,
        &to_p(&tm.board_corners_thermal),
        &to_p(&tm.board_corners_rgb),
    );
    let truth_rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len().max(1) as f64).sqrt();
    let truth_max = e.iter().cloned().fold(0.0, f64::max);
    progress("importing");
    let ds = out.join("dataset");
    let mut ic = import_cfg.clone();
    ic.replace = true;
    let rep = import(
        &SequenceDir::new(&seq).rgb_dir(),
        &SequenceDir::new(&seq).thermal_dir(),
        &cal_path,
        &ds,
        &ic,
        &mut |_, _| {},
    )?;
    let first = rc.frames.map_or(0, |f| f[0]);
    let (i, u) = label_iou(
        &liquids_data::DatasetDir::new(&ds).sequence(&ic.id),
        &seq,
        first,
        rep.frames,
    )?;
    let report = RigReport {
        render: rc,
        corners: cal.points,
        calibration_rms_px: cal.rms_px,
        truth_rms_px: truth_rms,
        truth_max_px: truth_max,
        iou: if u == 0 { 1.0 } else { i as f64 / u as f64 },
        frames: rep.frames,
        render_s,
        import: rep,
    };
    let p = out.join("rig.json");
    let text = serde_json::to_string_pretty(&report).map_err(|e| Error::File {
        path: p.clone(),
        what: e.to_string(),
    })?;
    liquids_data::generate::write_atomic(&p, text.as_bytes())?;
    Ok(report)
}
