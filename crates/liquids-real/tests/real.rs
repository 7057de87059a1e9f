//! The real-video path end to end on the synthetic rig (a tiny simulated pour seen by a colour
//! and a thermal camera), and its refusals of bad input.

use std::path::{Path, PathBuf};

use liquids_data::{Dataset, Experiment, Input, Part, Target};
use liquids_real::calibrate::{calibrate, CalibrationConfig};
use liquids_real::import::{import, ImportConfig};
use liquids_real::rig::run_rig;
use liquids_render::RenderConfig;

/// The shared tiny pour from a 90 % cup, so liquid leaves it within the first second.
fn tiny_sim(dir: &Path) {
    let mut cfg = liquids_fixtures::sim_config(1.0);
    cfg.scene.fill = 0.9;
    liquids_fixtures::simulate_into(&cfg, dir);
}

fn rig(root: &Path) -> PathBuf {
    let sim = root.join("sim");
    tiny_sim(&sim);
    let out = root.join("rig");
    let render = RenderConfig {
        view: "s-down-mid".parse().unwrap(),
        width: 256,
        height: 192,
        frames: Some([20, 26]),
        spp: 1,
        thermal: Some(liquids_render::ThermalConfig {
            width: 200,
            height: 150,
            ..Default::default()
        }),
        ..RenderConfig::default()
    };
    let ic = ImportConfig {
        id: "rig".into(),
        ..Default::default()
    };
    let r = run_rig(
        &sim,
        &render,
        &CalibrationConfig::default(),
        &ic,
        &out,
        &mut |_| {},
    )
    .unwrap();
    // The calibration is exact to a fraction of a pixel, the labels close to the truth.
    assert_eq!(r.corners, 48);
    assert!(r.truth_max_px <= 1.0, "{r:?}");
    assert!(r.calibration_rms_px <= 1.0, "{r:?}");
    assert!(r.iou >= 0.85, "IoU {}", r.iou);
    assert!(r.import.liquid_fraction > 0.001, "{:?}", r.import);
    out
}

#[test]
fn the_rig_calibrates_imports_and_every_reader_opens_the_result_and_bad_input_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let out = rig(d.path());
    let ds_root = out.join("dataset");

    // Every reader works on the imported recording: a test sequence of the detection splits.
    let ds = Dataset::open(&ds_root).unwrap();
    assert!(ds.synthetic().is_none());
    let test = ds.split(Experiment::E1, Part::Test);
    assert_eq!(test.len(), 1);
    assert_eq!(test[0].frames, 0..6);
    assert!(ds.split(Experiment::E3, Part::Test).is_empty());
    let s = liquids_data::reader::load_frame(&ds.dir(test[0]), 3, Input::Rgb, Target::Detection)
        .unwrap();
    assert_eq!((s.width, s.height, s.channels), (256, 192, 3));
    assert!(s.target.iter().any(|&t| t == 1));

    let seq = out.join("render");
    let cal = out.join("calibration.json");
    let (rgb, thermal) = (seq.join("rgb"), seq.join("thermal"));

    // Recordings of different lengths.
    let short = d.path().join("short");
    std::fs::create_dir_all(&short).unwrap();
    for f in ["000020.png", "000021.png", "000022.png"] {
        std::fs::copy(thermal.join(f), short.join(f)).unwrap();
    }
    let cfg = |id: &str| ImportConfig {
        id: id.into(),
        ..Default::default()
    };
    let e = import(&rgb, &short, &cal, &ds_root, &cfg("short"), &mut |_, _| {}).unwrap_err();
    assert!(
        e.to_string().contains("differ in length") && e.to_string().contains("--trim"),
        "{e}"
    );
    // With --trim, the overlap.
    let r = import(
        &rgb,
        &short,
        &cal,
        &ds_root,
        &ImportConfig {
            trim: true,
            ..cfg("short")
        },
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(r.frames, 3);
    assert_eq!(Dataset::open(&ds_root).unwrap().sequences().len(), 2);

    // An unreadable video names the file; nothing half-imported is left looking complete.
    let bad = d.path().join("broken.mp4");
    std::fs::write(&bad, b"not a video").unwrap();
    let e = import(&rgb, &bad, &cal, &ds_root, &cfg("broken"), &mut |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("broken.mp4"), "{e}");
    let corrupt = d.path().join("corrupt");
    std::fs::create_dir_all(&corrupt).unwrap();
    for f in std::fs::read_dir(&thermal).unwrap() {
        let p = f.unwrap().path();
        std::fs::copy(&p, corrupt.join(p.file_name().unwrap())).unwrap();
    }
    std::fs::write(corrupt.join("000023.png"), b"garbage").unwrap();
    let e = import(
        &rgb,
        &corrupt,
        &cal,
        &ds_root,
        &cfg("corrupt"),
        &mut |_, _| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("000023.png"), "{e}");
    assert!(!ds_root.join("sequences/corrupt").exists());
    assert!(Dataset::open(&ds_root)
        .unwrap()
        .sequences()
        .iter()
        .all(|s| s.id != "corrupt"));
    // A second import of the same id is refused without --replace.
    let e = import(&rgb, &thermal, &cal, &ds_root, &cfg("rig"), &mut |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("--replace"), "{e}");

    // A thermal image without the board: not enough usable points.
    let e = calibrate(
        &seq.join("calibration/rgb.png"),
        &thermal.join("000020.png"),
        None,
        &CalibrationConfig::default(),
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("000020.png") && e.to_string().contains("usable points"),
        "{e}"
    );
    // Collinear clicked pairs: a degenerate homography.
    let pts = d.path().join("pairs.csv");
    std::fs::write(
        &pts,
        "thermal_x,thermal_y,rgb_x,rgb_y\n10,10,12,11\n20,20,22,21\n30,30,32,31\n40,40,42,41\n50,50,52,51\n60,60,62,61\n",
    )
    .unwrap();
    let e = calibrate(
        &seq.join("calibration/rgb.png"),
        &seq.join("calibration/thermal.png"),
        Some(&pts),
        &CalibrationConfig::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("collinear"), "{e}");
}
