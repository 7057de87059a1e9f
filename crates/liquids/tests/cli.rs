//! The `liquids` command line, end to end.

use std::path::Path;
use std::process::{Command, Output};

fn liquids(args: &[&str], threads: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_liquids"));
    c.arg("--quiet").args(args);
    if let Some(t) = threads {
        c.env("RAYON_NUM_THREADS", t);
    }
    c.output().expect("run liquids")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const COARSE: &[&str] = &[
    "simulate",
    "--preset",
    "quick",
    "--spacing",
    "0.007",
    "--seconds",
    "1",
    "--fill",
    "0.9",
];

fn coarse(out: &Path, extra: &[&str], threads: Option<&str>) -> Output {
    let mut args: Vec<&str> = COARSE.to_vec();
    args.extend_from_slice(extra);
    args.push("--out");
    args.push(out.to_str().unwrap());
    liquids(&args, threads)
}

#[test]
fn unknown_names_list_the_valid_ones() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s");
    let o = liquids(
        &[
            "simulate",
            "--cup",
            "teapot",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("teapot") && e.contains("cup, bottle, mug"),
        "{e}"
    );
    let o = liquids(
        &[
            "simulate",
            "--trajectory",
            "medium",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(stderr(&o).contains("slow, fast, partial"), "{}", stderr(&o));
    let o = liquids(
        &["simulate", "--bowl", "cup", "--out", out.to_str().unwrap()],
        None,
    );
    // A source is not offered as a target.
    assert!(
        !o.status.success() && stderr(&o).contains("bowl, dog-dish, fruit-bowl"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
}

#[test]
fn cross_engine_without_its_peers_says_how_to_install_them_and_writes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("xe");
    // A shipped network by name, so that the run exists and the peers are what is missing.
    let o = liquids_cached(
        &d.path().join("cache"),
        &[
            "bench",
            "cross-engine",
            "--network",
            "e1-cnn=e1-cnn",
            "--dataset",
            "dataset",
            "--python",
            "/nonexistent/bin/python",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("mitsuba") && e.contains("setup.sh") && e.contains("/nonexistent/bin/python"),
        "{e}"
    );
    assert!(
        !out.exists(),
        "nothing is written before the peers are found"
    );
    let o = liquids(
        &[
            "bench",
            "cross-engine",
            "--network",
            "nameless",
            "--out",
            "x",
        ],
        None,
    );
    assert!(
        stderr(&o).contains("expected NAME=RUN_DIR"),
        "{}",
        stderr(&o)
    );
    // A run that is not there is named before anything starts.
    let o = liquids(
        &[
            "bench",
            "cross-engine",
            "--network",
            "a=runs/a",
            "--out",
            "x",
        ],
        None,
    );
    assert!(
        stderr(&o).contains("runs/a: no such file"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bad_fill_duration_and_output_give_one_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s");
    for (args, want) in [
        (vec!["--fill", "1.5"], "fill"),
        (vec!["--fill", "0"], "fill"),
        (vec!["--seconds", "-2"], "duration"),
        (vec!["--seconds", "0"], "duration"),
    ] {
        let mut a = vec!["simulate", "--out", out.to_str().unwrap()];
        a.extend(args.iter());
        let o = liquids(&a, None);
        assert!(!o.status.success());
        assert!(stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
    }
    assert!(!out.exists());
    // An output directory inside a regular file cannot be made.
    let file = dir.path().join("file");
    std::fs::write(&file, b"x").unwrap();
    let o = coarse(&file.join("sim"), &[], None);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains(file.to_str().unwrap()),
        "{}",
        stderr(&o)
    );
}

/// Water's surface tension by default, recorded in `sim.json`; `--surface-tension 0` switches
/// it off and changes the pour; a negative or non-finite coefficient is refused by name.
#[test]
fn surface_tension_is_waters_unless_set_and_bad_values_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let solver = |d: &Path| -> serde_json::Value {
        let j: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("sim.json")).unwrap()).unwrap();
        j["config"]["solver"].clone()
    };
    let on = dir.path().join("on");
    let o = coarse(&on, &[], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!((solver(&on)["surface_tension"].as_f64().unwrap() - 0.0728).abs() < 1e-6);
    assert_eq!(solver(&on)["adhesion"].as_f64(), Some(0.0));
    let off = dir.path().join("off");
    let o = coarse(&off, &["--surface-tension", "0"], None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(solver(&off)["surface_tension"].as_f64(), Some(0.0));
    let read = |d: &Path| std::fs::read(d.join("particles.lqp")).unwrap();
    assert!(read(&on) != read(&off));
    for (flag, value, name) in [
        ("--surface-tension", "-0.1", "surface_tension"),
        ("--surface-tension", "NaN", "surface_tension"),
        ("--adhesion", "-1", "adhesion"),
        ("--adhesion", "inf", "adhesion"),
    ] {
        let o = coarse(&dir.path().join("bad"), &[flag, value], None);
        assert!(!o.status.success());
        assert!(stderr(&o).contains(name), "{flag} {value}: {}", stderr(&o));
    }
}

#[test]
fn same_bytes_with_one_or_two_threads_and_rerun_skips() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    let oa = coarse(&a, &["--export", "ply"], Some("1"));
    assert!(oa.status.success(), "{}", stderr(&oa));
    let ob = coarse(&b, &["--export", "ply"], Some("2"));
    assert!(ob.status.success(), "{}", stderr(&ob));
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert!(read(&a, "particles.lqp") == read(&b, "particles.lqp"));
    assert!(read(&a, "ply/000029.ply") == read(&b, "ply/000029.ply"));
    assert_eq!(std::fs::read_dir(a.join("ply")).unwrap().count(), 30);
    let summary = String::from_utf8_lossy(&oa.stdout);
    assert!(
        summary.contains("cup-bowl-90-slow") && summary.contains("leaks 0"),
        "{summary}"
    );
    // Rerunning the same simulation is a no-op; a different one into the same place is refused.
    let again = coarse(&a, &["--export", "ply"], None);
    assert!(again.status.success());
    let other = coarse(&a, &["--seed", "3"], None);
    assert!(!other.status.success());
    assert!(
        stderr(&other).contains("different simulation"),
        "{}",
        stderr(&other)
    );
    // No temporary directories are left.
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains("partial")), "{names:?}");
}

#[test]
fn render_writes_a_sequence_and_names_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    let o = coarse(&sim, &[], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let seq = dir.path().join("seq");
    let render = |extra: &[&str], out: &Path| {
        let mut args = vec!["render", "--sim", sim.to_str().unwrap(), "--spp", "1"];
        if !extra.contains(&"--size") {
            args.extend_from_slice(&["--size", "48x36"]);
        }
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", out.to_str().unwrap()]);
        liquids(&args, None)
    };
    let o = render(
        &[
            "--view",
            "ne-down-far",
            "--background",
            "5",
            "--env",
            "7",
            "--cup-texture",
            "wood",
            "--bowl-texture",
            "6",
            "--ior",
            "1.2",
            "--reflectivity",
            "none",
            "--frames",
            "3..5",
        ],
        &seq,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(seq.join("rgb/000003.png").exists() && seq.join("labels/000004.png").exists());
    assert!(!seq.join("rgb/000005.png").exists());
    let meta = std::fs::read_to_string(seq.join("meta.json")).unwrap();
    assert!(
        meta.contains("\"ne-down-far\"")
            && meta.contains("\"wood\"")
            && meta.contains("terracotta")
    );
    // A photographic background brings its own real panorama; an HDR panorama exports as
    // EXR (linear radiance with the exposure applied), named in scene.json.
    let photo = dir.path().join("photo");
    let o = render(
        &[
            "--background",
            "sunset",
            "--env-exposure",
            "-1",
            "--frames",
            "3..4",
        ],
        &photo,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let meta = std::fs::read_to_string(photo.join("meta.json")).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&meta).unwrap();
    assert_eq!(meta["config"]["background"]["photo"], "sunset");
    assert_eq!(meta["config"]["env"]["photo"], "sunset");
    assert_eq!(meta["config"]["env_exposure_ev"], -1.0);
    let scene = dir.path().join("scene");
    let o = liquids(
        &[
            "render",
            "--sim",
            sim.to_str().unwrap(),
            "--size",
            "48x36",
            "--frames",
            "3",
            "--env",
            "courtyard",
            "--export-scene",
            scene.to_str().unwrap(),
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let sj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(scene.join("scene.json")).unwrap()).unwrap();
    assert_eq!(sj["environment"]["image"], "env.exr");
    assert_eq!(sj["environment"]["exposure_ev"], 0.0);
    let exr = image::open(scene.join("env.exr")).unwrap().into_rgb32f();
    assert_eq!(exr.dimensions(), (1024, 512));
    assert!(
        exr.pixels().any(|p| p[0] > 1.0),
        "the HDR range was not kept"
    );
    assert!(!scene.join("env.png").exists());
    // Bad input: one clear error naming the value or file; nothing finished left behind.
    let cases: &[(&[&str], &str)] = &[
        (&["--env-exposure", "99"], "env_exposure_ev"),
        (&["--env", "3", "--env-exposure", "1"], "HDR"),
        (&["--env", "beach"], "beach"),
        (&["--view", "s-sideways-mid"], "s-sideways-mid"),
        (&["--size", "0x300"], "width"),
        (&["--size", "9000x300"], "8192"),
        (&["--cup-texture", "paisley"], "paisley"),
        (
            &["--background", "/no/such/video.mp4"],
            "/no/such/video.mp4",
        ),
        (&["--env", "12"], "'12'"),
        (&["--reflectivity", "shiny"], "shiny"),
        (&["--frames", "40..50"], "frames"),
    ];
    for (k, (extra, needle)) in cases.iter().enumerate() {
        let out = dir.path().join(format!("bad{k}"));
        let o = render(extra, &out);
        let e = stderr(&o);
        assert!(!o.status.success() && e.contains(needle), "{extra:?}: {e}");
        assert!(!out.join("meta.json").exists());
    }
    let o = render(&[], &dir.path().join("nosim-out"));
    assert!(o.status.success());
    let missing = dir.path().join("missing-sim");
    let o = liquids(
        &[
            "render",
            "--sim",
            missing.to_str().unwrap(),
            "--out",
            dir.path().join("m").to_str().unwrap(),
        ],
        None,
    );
    assert!(
        !o.status.success() && stderr(&o).contains("missing-sim"),
        "{}",
        stderr(&o)
    );
}

/// The shared tiny dataset with a third scene, 0.5 s of pour and 8 frames at 64x48 (so that a
/// run lasts long enough to be killed mid-way), as a TOML file.
fn tiny_toml(dir: &Path) -> std::path::PathBuf {
    let mut c = liquids_fixtures::dataset();
    c.scenes.push("cup-dog-dish-90-fast".into());
    c.sim_seconds = 0.5;
    c.frames = [4, 12];
    c.width = 64;
    c.height = 48;
    let p = dir.join("tiny.toml");
    std::fs::write(&p, c.to_toml_documented()).unwrap();
    p
}

fn tree(root: &Path) -> std::collections::BTreeMap<std::path::PathBuf, Vec<u8>> {
    liquids_data::verify::reproducible_files(root).unwrap()
}

fn generate_cmd(toml: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_liquids"));
    c.args([
        "--quiet",
        "generate",
        "--preset",
        toml.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .args(extra);
    c
}

#[test]
fn shard_processes_and_a_killed_run_give_the_same_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let toml = tiny_toml(dir.path());
    let whole = dir.path().join("whole");
    let o = generate_cmd(&toml, &whole, &[]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let o = liquids(&["dataset", "verify", whole.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = tree(&whole);

    // Three shard processes at once per phase (sims, then renders), one with its shard from
    // Slurm's variables and one from a Kubernetes Indexed Job's.
    let sharded = dir.path().join("sharded");
    for phase in ["sims", "renders"] {
        let mut a = generate_cmd(&toml, &sharded, &["--phase", phase, "--shard", "0/3"]);
        let mut b = generate_cmd(&toml, &sharded, &["--phase", phase]);
        b.env("SLURM_ARRAY_TASK_ID", "2")
            .env("SLURM_ARRAY_TASK_COUNT", "3")
            .env("SLURM_ARRAY_TASK_MIN", "1");
        let mut c = generate_cmd(&toml, &sharded, &["--phase", phase]);
        c.env("JOB_COMPLETION_INDEX", "2")
            .env("LIQUIDS_SHARDS", "3");
        let children: Vec<_> = [a.spawn(), b.spawn(), c.spawn()]
            .into_iter()
            .map(|c| c.unwrap())
            .collect();
        for ch in children {
            let o = ch.wait_with_output().unwrap();
            assert!(o.status.success(), "{phase}: {}", stderr(&o));
        }
    }
    assert_eq!(
        tree(&sharded),
        reference,
        "sharded run differs from the unsharded one"
    );

    // Kill -9 at moments spread over the run, then finish: same bytes, verify passes.
    let killed = dir.path().join("killed");
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos() as u64;
    let mut interrupted = 0;
    for round in 0..3u64 {
        let mut child = generate_cmd(&toml, &killed, &[]).spawn().unwrap();
        let ms = 150
            + (seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(round * 1442695040888963407)
                >> 33)
                % 900;
        std::thread::sleep(std::time::Duration::from_millis(ms));
        if child.try_wait().unwrap().is_none() {
            interrupted += 1;
        }
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
    }
    assert!(interrupted > 0, "no run was still going when killed");
    let o = generate_cmd(&toml, &killed, &[]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let o = liquids(&["dataset", "verify", killed.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stdout));
    let got = tree(&killed);
    let partial: Vec<_> = got
        .keys()
        .filter(|p| p.to_string_lossy().contains(".partial"))
        .collect();
    // Leftover partial directories of a killed run are redone, never left in the dataset.
    assert!(partial.is_empty(), "{partial:?}");
    assert_eq!(got, reference, "a killed and resumed run differs");

    // verify reports a broken frame and fails; --repair fixes it.
    let victim = whole.join("sequences/s000002/depth/000007.png");
    std::fs::write(&victim, b"not a png").unwrap();
    let o = liquids(&["dataset", "verify", whole.to_str().unwrap()], None);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("s000002/depth/000007.png"));
    let o = liquids(
        &["dataset", "verify", "--repair", whole.to_str().unwrap()],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(tree(&whole), reference);
    let o = liquids(&["dataset", "stats", whole.to_str().unwrap()], None);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("6 sequences"));

    // Bad shard specs.
    for bad in ["3/2", "0/0", "a/b"] {
        let o = generate_cmd(&toml, &dir.path().join("bad"), &["--shard", bad])
            .output()
            .unwrap();
        assert!(
            !o.status.success() && stderr(&o).contains(bad),
            "{bad}: {}",
            stderr(&o)
        );
    }
}

/// `liquids train` of a 2-iteration LSTM-CNN on `ds` into `out`; its last weights.
fn train_real(ds: &Path, out: &Path, threads: Option<&str>) -> Vec<u8> {
    let o = liquids(
        &[
            "train",
            "--model",
            "lstm",
            "--task",
            "detection",
            "--dataset",
            ds.to_str().unwrap(),
            "--split",
            "e1",
            "--iterations",
            "2",
            "--unroll",
            "3",
            "--batch",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
        threads,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::read(out.join("checkpoints/00000002/weights.safetensors")).unwrap()
}

/// A coarse pour through `real rig` (render with a thermal camera, calibrate, import), then
/// calibrated and imported again by hand as a training dataset, and an LSTM-CNN fine-tuned on
/// it: made once for the tests of real video.
struct RealRig {
    /// Holds the files while the tests run.
    _d: tempfile::TempDir,
    /// The rig's rendered sequence (`rgb/`, `thermal/`, `calibration/`).
    seq: std::path::PathBuf,
    /// The hand calibration.
    cal: std::path::PathBuf,
    /// The imported dataset (one training recording, `pour1`).
    ds: std::path::PathBuf,
    /// The rig command's standard output.
    rig_stdout: String,
    /// The hand calibration's standard output.
    calibrate_stdout: String,
    /// The fine-tuned run and its last weights.
    run: std::path::PathBuf,
    weights: Vec<u8>,
}

fn real_rig() -> &'static RealRig {
    static RIG: std::sync::OnceLock<RealRig> = std::sync::OnceLock::new();
    RIG.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let sim = d.path().join("sim");
        let o = liquids(
            &[
                "simulate",
                "--preset",
                "quick",
                "--spacing",
                "0.008",
                "--seconds",
                "1",
                "--fill",
                "0.9",
                "--trajectory",
                "fast",
                "--out",
                sim.to_str().unwrap(),
            ],
            None,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let rig = d.path().join("rig");
        let o = liquids(
            &[
                "real",
                "rig",
                "--sim",
                sim.to_str().unwrap(),
                "--frames",
                "20..26",
                "--size",
                "256x192",
                "--thermal-size",
                "200x150",
                "--out",
                rig.to_str().unwrap(),
            ],
            None,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let out = String::from_utf8_lossy(&o.stdout);
        // Calibrate and import again by hand, this time as training data.
        let seq = rig.join("render");
        let cal = d.path().join("calib.json");
        let o = liquids(
            &[
                "real",
                "calibrate",
                "--rgb",
                seq.join("calibration/rgb.png").to_str().unwrap(),
                "--thermal",
                seq.join("calibration/thermal.png").to_str().unwrap(),
                "--out",
                cal.to_str().unwrap(),
            ],
            None,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let calibrate_stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        let ds = d.path().join("real");
        let o = liquids(
            &[
                "real",
                "import",
                "--rgb",
                seq.join("rgb").to_str().unwrap(),
                "--thermal",
                seq.join("thermal").to_str().unwrap(),
                "--calibration",
                cal.to_str().unwrap(),
                "--id",
                "pour1",
                "--part",
                "train",
                "--out",
                ds.to_str().unwrap(),
            ],
            None,
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let o = liquids(&["dataset", "verify", ds.to_str().unwrap()], None);
        assert!(o.status.success(), "{}", stderr(&o));
        let run = d.path().join("run");
        let weights = train_real(&ds, &run, None);
        RealRig {
            seq,
            cal,
            ds,
            rig_stdout: out.into_owned(),
            calibrate_stdout,
            run,
            weights,
            _d: d,
        }
    })
}

#[test]
fn real_rig_scores_its_import_against_the_exact_labels() {
    let r = real_rig();
    assert!(
        r.rig_stdout.contains("IoU with the exact visible liquid"),
        "{}",
        r.rig_stdout
    );
}

#[test]
fn a_hand_calibrated_import_is_a_verified_dataset() {
    let r = real_rig();
    assert!(
        r.calibrate_stdout.contains("RMS reprojection error"),
        "{}",
        r.calibrate_stdout
    );
    let o = liquids(&["dataset", "verify", r.ds.to_str().unwrap()], None);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn scoring_while_training_needs_held_out_sequences() {
    let r = real_rig();
    let (d, ds) = (tempfile::tempdir().unwrap(), &r.ds);
    // This dataset has only a training sequence.
    let o = liquids(
        &[
            "train",
            "--dataset",
            ds.to_str().unwrap(),
            "--iterations",
            "2",
            "--eval-every",
            "1",
            "--out",
            d.path().join("scored").to_str().unwrap(),
        ],
        None,
    );
    assert!(
        !o.status.success() && stderr(&o).contains("split e1 has no test sequences"),
        "{}",
        stderr(&o)
    );
    assert!(!d.path().join("scored").exists());
}

#[test]
fn fine_tuning_on_real_video_gives_the_same_weights_at_any_thread_count() {
    let r = real_rig();
    let d = tempfile::tempdir().unwrap();
    // The CPU kernels give the same weights whatever the thread count.
    for threads in ["1", "3"] {
        let again = train_real(
            &r.ds,
            &d.path().join(format!("run-{threads}")),
            Some(threads),
        );
        assert!(
            again == r.weights,
            "{threads} threads changed the trained weights"
        );
    }
}

#[test]
fn prediction_writes_a_side_by_side_video_of_a_real_recording() {
    let r = real_rig();
    let d = tempfile::tempdir().unwrap();
    let pred = d.path().join("pred");
    let o = liquids(
        &[
            "predict",
            "--checkpoint",
            r.run.to_str().unwrap(),
            "--input",
            r.ds.join("sequences/pour1").to_str().unwrap(),
            "--video",
            "--out",
            pred.to_str().unwrap(),
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(pred.join("000005.png").exists() && pred.join("overlays/000005.png").exists());
    let mp4 = pred.join("side_by_side.mp4");
    let frames = pred.join("side_by_side");
    // An MP4 when ffmpeg is installed (CI installs it), else the frames: exactly one of them.
    let has_ffmpeg = Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if has_ffmpeg {
        assert!(
            mp4.exists() && !frames.exists(),
            "ffmpeg is installed but no MP4"
        );
        let head = std::fs::read(&mp4).unwrap();
        assert_eq!(&head[4..8], b"ftyp", "not an MP4");
    } else {
        println!("ffmpeg not installed: checking the side-by-side frames instead of the MP4");
        assert!(!mp4.exists());
        let f = image::open(frames.join("000000.png")).unwrap();
        assert_eq!((f.width(), f.height()), (3 * 256, 192));
    }
}

#[test]
fn an_import_whose_frames_do_not_fit_the_calibration_is_refused_naming_the_file() {
    let r = real_rig();
    let d = tempfile::tempdir().unwrap();
    // A mismatched calibration is refused naming the file.
    let small = d.path().join("small");
    std::fs::create_dir_all(&small).unwrap();
    image::RgbImage::new(10, 8)
        .save(small.join("000000.png"))
        .unwrap();
    let o = liquids(
        &[
            "real",
            "import",
            "--rgb",
            small.to_str().unwrap(),
            "--thermal",
            r.seq.join("thermal").to_str().unwrap(),
            "--calibration",
            r.cal.to_str().unwrap(),
            "--trim",
            "--out",
            d.path().join("real").to_str().unwrap(),
        ],
        None,
    );
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("000000.png") && stderr(&o).contains("calibration"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn dataset_dump_writes_the_readers_items_as_npy() {
    use liquids_data::reader::{Dataset, RunDataset};
    use liquids_data::{Experiment, Input, Part, Target};
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("tiny.toml");
    std::fs::write(&toml, liquids_fixtures::dataset().to_toml_documented()).unwrap();
    let ds_dir = dir.path().join("ds");
    let o = generate_cmd(&toml, &ds_dir, &[]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("dump");
    let (d, o) = (ds_dir.to_str().unwrap(), out.to_str().unwrap());
    let args = [
        "dataset", "dump", d, "--reader", "windows", "--split", "e4", "--task", "both",
    ];
    let o = liquids(
        &[
            &args[..],
            &[
                "--length", "2", "--crop", "20", "--seed", "5", "--items", "3", "--out", o,
            ],
        ]
        .concat(),
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let ds = Dataset::open(&ds_dir).unwrap();
    let seqs = ds.split(Experiment::E4, Part::Train);
    let r = RunDataset::windows(&ds, &seqs, 2, Input::Rgb, Target::Tracking).with_crop(Some(20), 5);
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("items.json")).unwrap()).unwrap();
    assert_eq!(meta["reader_items"], r.len());
    assert_eq!(meta["items"], 3);
    for i in 0..3 {
        let want = r.get(i).unwrap();
        let (shape, x) = liquids_nets::npy::read(&out.join(format!("{i:06}.input.npy"))).unwrap();
        assert_eq!(shape, vec![2, 3, 20, 20]);
        let flat: Vec<f32> = want.iter().flat_map(|s| s.input.clone()).collect();
        assert_eq!(x, flat, "item {i}");
        let (shape, t) = liquids_nets::npy::read(&out.join(format!("{i:06}.target.npy"))).unwrap();
        assert_eq!(shape, vec![2, 20, 20]);
        let flat: Vec<f32> = want
            .iter()
            .flat_map(|s| s.target.iter().map(|&v| v as f32))
            .collect();
        assert_eq!(t, flat, "item {i}");
    }
    assert!(!out.join("000003.input.npy").exists());
    // A part with no sequences is an error naming the dataset and the split.
    let o = liquids(
        &[
            "dataset",
            "dump",
            d,
            "--split",
            "e2",
            "--part",
            "train",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("no sequences in the train part of e2"),
        "{}",
        stderr(&o)
    );
}

/// `--device`: clap lists the devices; a GPU device the binary was not built for is refused
/// with how to build it; with `--features wgpu` (and a Vulkan device, e.g. Mesa's lavapipe)
/// `liquids train --device wgpu` trains, with the losses `flex` gives from the same seed.
#[test]
fn train_device_wgpu_trains_like_flex_or_says_how_to_build_it() {
    let dir = tempfile::tempdir().unwrap();
    let o = liquids(&["train", "--device", "tpu"], None);
    assert!(
        !o.status.success() && stderr(&o).contains("flex, cpu, wgpu, cuda"),
        "{}",
        stderr(&o)
    );
    let toml = dir.path().join("tiny.toml");
    std::fs::write(&toml, liquids_fixtures::dataset().to_toml_documented()).unwrap();
    let ds = dir.path().join("ds");
    let o = generate_cmd(&toml, &ds, &[]).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let train = |device: &str| {
        let out = dir.path().join(device);
        let o = liquids(
            &[
                "train",
                "--model",
                "cnn",
                "--dataset",
                ds.to_str().unwrap(),
                "--iterations",
                "2",
                "--batch",
                "2",
                "--lr",
                "5e-4",
                "--device",
                device,
                "--out",
                out.to_str().unwrap(),
            ],
            None,
        );
        (o, out)
    };
    let (o, _) = train("cuda");
    if !cfg!(feature = "cuda") {
        assert!(
            !o.status.success() && stderr(&o).contains("--features cuda"),
            "{}",
            stderr(&o)
        );
    }
    let (o, gpu) = train("wgpu");
    if !cfg!(feature = "wgpu") {
        assert!(
            !o.status.success() && stderr(&o).contains("--features wgpu"),
            "{}",
            stderr(&o)
        );
        eprintln!("skipped the wgpu run: this build has no wgpu feature");
        return;
    }
    if !o.status.success() && std::env::var_os("LIQUIDS_REQUIRE_WGPU").is_none() {
        eprintln!("skipped the wgpu run: no wgpu device ({})", stderr(&o));
        return;
    }
    assert!(o.status.success(), "{}", stderr(&o));
    let (o, cpu) = train("flex");
    assert!(o.status.success(), "{}", stderr(&o));
    let losses = |run: &Path| -> Vec<f64> {
        std::fs::read_to_string(run.join("metrics.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).unwrap()["loss"]
                    .as_f64()
                    .unwrap()
            })
            .collect()
    };
    let (a, b) = (losses(&cpu), losses(&gpu));
    assert_eq!(a.len(), 2);
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-4 * x.abs(), "flex {a:?}, wgpu {b:?}");
    }
    assert!(gpu
        .join("checkpoints/00000002/weights.safetensors")
        .is_file());
}

/// `liquids pour`: perception without a network and a volume model is refused, saying what
/// it needs; so is a detection network; a request above the source's content is refused with
/// the content; nothing is written.
#[test]
fn pour_refuses_what_it_cannot_do_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("trial");
    let o = liquids(
        &["pour", "--target-ml", "50", "--out", out.to_str().unwrap()],
        None,
    );
    assert!(
        !o.status.success()
            && stderr(&o).contains("--oracle")
            && stderr(&o).contains("--volume-model"),
        "{}",
        stderr(&o)
    );
    let run = dir.path().join("detector");
    std::fs::create_dir_all(&run).unwrap();
    let c = liquids_nets::training::TrainConfig::paper(
        liquids_nets::ModelKind::Lstm,
        liquids_data::Target::Detection,
        dir.path().into(),
        liquids_data::Experiment::E1,
    );
    std::fs::write(run.join("config.json"), serde_json::to_string(&c).unwrap()).unwrap();
    let o = liquids(
        &[
            "pour",
            "--target-ml",
            "50",
            "--checkpoint",
            run.to_str().unwrap(),
            "--volume-model",
            dir.path().join("vol").to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(
        !o.status.success() && stderr(&o).contains("a detection network"),
        "{}",
        stderr(&o)
    );
    let o = liquids(
        &[
            "pour",
            "--fill",
            "0.3",
            "--target-ml",
            "900",
            "--oracle",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(
        !o.status.success() && stderr(&o).contains("at most the source's content"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
}

#[test]
fn compare_judges_two_evaluations_and_names_what_is_missing() {
    use liquids_eval::evaluation::write_sequences;
    use liquids_eval::Accumulator;
    let d = tempfile::tempdir().unwrap();
    // Eight test sequences; B finds the liquid, A a shifted copy of it.
    let (w, h) = (12, 10);
    let truth: Vec<bool> = (0..w * h).map(|i| i % 5 == 0).collect();
    let eval = |name: &str, good: bool| {
        let per: Vec<(String, Accumulator)> = (0..8)
            .map(|k| {
                let p: Vec<f32> = (0..w * h)
                    .map(|i| {
                        let hit = if good { truth[i] } else { (i + k) % 3 == 0 };
                        if hit {
                            0.9
                        } else {
                            0.1
                        }
                    })
                    .collect();
                let mut acc = Accumulator::new(&[0.0, 1.0, 2.0, 4.0, 8.0]);
                acc.add(&p, &truth, w, h);
                (format!("s{k:06}"), acc)
            })
            .collect();
        let dir = d.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        write_sequences(&dir, &per).unwrap();
        dir
    };
    let (a, b) = (eval("a", false), eval("b", true));
    // (A's shifted copy is as good as B within 2 pixels: compared at slack 0.)
    let o = liquids(
        &[
            "compare",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--slack",
            "0",
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("paired") && text.contains("B > A held"),
        "{text}"
    );
    let o = liquids(
        &[
            "compare",
            b.to_str().unwrap(),
            a.to_str().unwrap(),
            "--slack",
            "0",
            "--json",
        ],
        None,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["verdict"], "did_not_hold");
    assert_eq!(j["paired"], true);
    assert!(j["difference_ci95"][1].as_f64().unwrap() < 0.0);
    // A directory without per-sequence counts, and a slack they were not scored at.
    let o = liquids(
        &["compare", a.to_str().unwrap(), d.path().to_str().unwrap()],
        None,
    );
    assert!(
        !o.status.success() && stderr(&o).contains("sequences.json"),
        "{}",
        stderr(&o)
    );
    let o = liquids(
        &[
            "compare",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--slack",
            "3",
        ],
        None,
    );
    assert!(
        !o.status.success() && stderr(&o).contains("slack 3"),
        "{}",
        stderr(&o)
    );
}

/// `liquids` with shipped networks written out into `cache`, not `~/.cache`.
fn liquids_cached(cache: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_liquids"))
        .arg("--quiet")
        .args(args)
        .env("LIQUIDS_CACHE", cache)
        .output()
        .expect("run liquids")
}

#[test]
fn shipped_networks_are_listed_and_taken_by_name_wherever_a_checkpoint_is() {
    let d = tempfile::tempdir().unwrap();
    let cache = d.path().join("cache");
    let names = [
        "e1-cnn", "e1-mfcnn", "e1-lstm", "e2-lstm", "e3-cnn", "e3-mfcnn", "e3-lstm", "e4-lstm",
    ];
    let o = liquids_cached(&cache, &["models"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout).into_owned();
    let index: serde_json::Value =
        serde_json::from_slice(&liquids_cached(&cache, &["models", "--json"]).stdout).unwrap();
    let models = index["models"].as_array().unwrap();
    assert_eq!(
        models
            .iter()
            .map(|m| m["name"].as_str().unwrap())
            .collect::<Vec<_>>(),
        names
    );
    for m in models {
        let f1 = m["results"]["best_f1"].as_f64().unwrap();
        let line = table
            .lines()
            .find(|l| l.starts_with(&format!("{} ", m["name"].as_str().unwrap())))
            .unwrap_or_else(|| panic!("{table}"));
        assert!(line.contains(&format!("{f1:.3}")), "{line}");
    }

    // predict by name, on one frame.
    let frame = d.path().join("frame.png");
    image::RgbImage::from_fn(64, 48, |x, y| {
        image::Rgb([(x * 4) as u8, (y * 5) as u8, 128])
    })
    .save(&frame)
    .unwrap();
    let out = d.path().join("pred");
    let o = liquids_cached(
        &cache,
        &[
            "predict",
            "--checkpoint",
            "e1-cnn",
            "--input",
            frame.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("frame.png").is_file());

    // The name is a run: its config.json says what it was trained for.
    let o = liquids_cached(
        &cache,
        &[
            "pour",
            "train-volume",
            "--dataset",
            d.path().to_str().unwrap(),
            "--checkpoint",
            "e1-cnn",
            "--out",
            d.path().join("vol").to_str().unwrap(),
        ],
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("a detection network"), "{}", stderr(&o));

    // A name that is neither a path nor shipped: the error lists the names.
    let o = liquids_cached(
        &cache,
        &[
            "eval",
            "--checkpoint",
            "e1-lsmt",
            "--dataset",
            d.path().to_str().unwrap(),
            "--out",
            d.path().join("ev").to_str().unwrap(),
        ],
    );
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("e1-lsmt") && err.contains(&names.join(", ")),
        "{err}"
    );
    // An existing path of that name wins over the name.
    let here = d.path().join("e1-cnn");
    std::fs::create_dir_all(&here).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_liquids"))
        .current_dir(d.path())
        .args([
            "--quiet",
            "predict",
            "--checkpoint",
            "e1-cnn",
            "--input",
            frame.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .env("LIQUIDS_CACHE", &cache)
        .output()
        .unwrap();
    assert!(
        !o.status.success(),
        "an empty directory e1-cnn was taken as the shipped network"
    );
}
