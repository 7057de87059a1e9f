//! Integration tests of the solver: a short coarse pour and a coarse dam break.

use std::path::Path;

use liquids_scene::{ContainerKind, SceneConfig, Trajectory};
use liquids_sim::config::TiltLimits;
use liquids_sim::controlled::{self, ControlledPour};
use liquids_sim::dam_break::{self, DamBreakConfig};
use liquids_sim::sim_dir::{read_meta, read_poses};
use liquids_sim::volumes;
use liquids_sim::{simulate, Error, FramesReader, Preset, SimConfig, SolverConfig};

fn coarse_pour() -> SimConfig {
    let scene = SceneConfig {
        source: ContainerKind::Cup,
        target: ContainerKind::Bowl,
        fill: 0.9,
        trajectory: Trajectory::Fast,
    };
    let mut cfg = SimConfig::new(scene, Preset::Quick);
    cfg.solver.spacing = 0.006;
    cfg.seconds = 3.0;
    cfg.settle_seconds = 0.2;
    cfg.seed = 7;
    cfg
}

fn run_with_threads(cfg: &SimConfig, out: &Path, threads: usize) -> liquids_sim::SimReport {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| simulate(cfg, out, &mut |_| {})).unwrap()
}

#[test]
fn coarse_pour_keeps_liquid_out_of_walls_incompressible_and_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = coarse_pour();
    let a = dir.path().join("one");
    let b = dir.path().join("two");
    let r1 = run_with_threads(&cfg, &a, 1);
    let r2 = run_with_threads(&cfg, &b, 2);

    // Same bytes whatever the thread count.
    let pa = std::fs::read(a.join("particles.lqp")).unwrap();
    let pb = std::fs::read(b.join("particles.lqp")).unwrap();
    assert!(pa == pb, "particle files differ between 1 and 2 threads");
    assert_eq!(
        std::fs::read(a.join("poses.json")).unwrap(),
        std::fs::read(b.join("poses.json")).unwrap()
    );
    assert_eq!(r1.substeps, r2.substeps);

    // No leaks, bounded compression, volume conserved, liquid actually poured.
    assert_eq!(r1.leaks.particles_ever_inside, 0, "{:?}", r1.leaks);
    assert!(
        r1.density_error_mean <= 0.01,
        "mean density error {}",
        r1.density_error_mean
    );
    assert!(r1.volume.seeding_error.abs() < 0.05, "{:?}", r1.volume);
    assert_eq!(r1.volume.change, 0.0);
    assert!(
        r1.fractions.in_source < 0.9,
        "nothing poured: {:?}",
        r1.fractions
    );
    assert!(r1.particles > 300);
    let f = &r1.fractions;
    assert!((f.in_target + f.in_source + f.on_table + f.elsewhere - 1.0).abs() < 1e-9);

    // The files say what they hold.
    let meta = read_meta(&a).unwrap();
    assert_eq!(meta.id, "cup-bowl-90-fast");
    assert_eq!(meta.config, cfg);
    assert_eq!(meta.quality.particles, r1.particles);
    let poses = read_poses(&a).unwrap();
    assert_eq!(poses.frames.len(), 90);
    assert!((poses.frames[60].tilt_deg - 36.0).abs() < 1e-9);
    let mut reader = FramesReader::open(&a).unwrap();
    assert_eq!((reader.len(), reader.particles()), (90, r1.particles));
    let last = reader.frame(89).unwrap();
    assert!(last.positions.iter().all(|p| p.z > 0.0 && p.is_finite()));

    // volumes.csv: every frame, the particles' volume in all, equal to measuring the frames
    // again (as for a directory made before the file), and the last frame's shares are
    // sim.json's fractions.
    let v = volumes::read(&a).unwrap();
    assert_eq!(v.len(), 90);
    let total = r1.particles as f64 * 0.006f64.powi(3) * 1e6;
    for r in &v {
        let sum = r.source_ml + r.target_ml + r.table_ml + r.elsewhere_ml;
        assert!(
            (sum - total).abs() < 0.01,
            "frame {}: {sum} of {total} ml",
            r.frame
        );
    }
    assert!((v[0].source_ml - total).abs() < 0.01);
    assert!((v[89].target_ml / total - f.in_target).abs() < 1e-4);
    std::fs::remove_file(a.join(volumes::FILE)).unwrap();
    let measured = volumes::read_or_measure(&a).unwrap();
    for (x, y) in v.iter().zip(&measured) {
        assert_eq!(x.frame, y.frame);
        assert!(
            (x.target_ml - y.target_ml).abs() < 1e-3 && (x.source_ml - y.source_ml).abs() < 1e-3
        );
    }
}

/// A controller's pour: tilt at the limit until 30 ml are in the target, then back upright;
/// the limits hold, and the directory is a simulation like any other, with the tilts taken.
#[test]
fn a_controlled_pour_follows_its_limits_and_records_its_actions() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = coarse_pour();
    cfg.seconds = 4.0;
    let limits = TiltLimits {
        max_speed_deg_s: 40.0,
        max_accel_deg_s2: 120.0,
        max_tilt_deg: 110.0,
    };
    let out = dir.path().join("trial");
    let mut pour = ControlledPour::begin(&cfg, limits, &out).unwrap();
    assert!(!out.exists(), "staged until finished");
    let (mut returning, mut prev) = (false, 0.0f64);
    while pour.can_step() {
        let v = pour.volumes();
        returning |= v.target_ml >= 30.0;
        let cmd = if returning { -1000.0 } else { 1000.0 };
        pour.step(cmd).unwrap();
        let (tilt, rate) = pour.tilt();
        // The acceleration limit, but on the frame that arrives at upright.
        let dv = if tilt == 0.0 { 3.0 * 4.0 } else { 4.0 };
        assert!(
            rate.abs() <= 40.0 + 1e-9 && (rate - prev).abs() <= dv + 1e-9,
            "rate {prev} -> {rate} at tilt {tilt}"
        );
        assert!((0.0..=110.0).contains(&tilt));
        prev = rate;
        if returning && tilt == 0.0 {
            break;
        }
    }
    let frames = pour.frame() + 1;
    assert!(returning, "30 ml never reached the target");
    let report = pour.finish().unwrap();
    assert_eq!(report.frames, frames);
    let meta = read_meta(&out).unwrap();
    assert_eq!(meta.config.control, Some(limits));
    assert!((meta.config.seconds - frames as f64 / 30.0).abs() < 1e-9);
    let poses = read_poses(&out).unwrap();
    assert_eq!(poses.frames.len(), frames);
    let actions = std::fs::read_to_string(out.join(controlled::ACTIONS_FILE)).unwrap();
    let lines: Vec<&str> = actions.lines().collect();
    assert_eq!(lines.len(), frames, "a header and one line per step");
    let last: Vec<f64> = lines[frames - 1]
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    assert!((last[4] - poses.frames[frames - 1].tilt_deg).abs() < 1e-5);
    assert_eq!(poses.frames[frames - 1].tilt_deg, 0.0);
    let v = volumes::read(&out).unwrap();
    assert_eq!(v.len(), frames);
    assert!(v[frames - 1].target_ml >= 30.0);
    assert_eq!(FramesReader::open(&out).unwrap().len(), frames);
    assert_eq!(report.leaks.particles_ever_inside, 0, "{:?}", report.leaks);
}

#[test]
fn blow_up_stops_with_the_frame_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = coarse_pour();
    cfg.settle_seconds = 0.0;
    // A speed bound that gravity alone exceeds within the first frames.
    cfg.solver.max_speed = 0.05;
    let out = dir.path().join("sim");
    let err = simulate(&cfg, &out, &mut |_| {}).unwrap_err();
    match &err {
        Error::BlowUpInFrame { frame, .. } => assert!(*frame >= 1 && *frame < 10, "{err}"),
        other => panic!("unexpected error {other}"),
    }
    assert!(err.to_string().contains("frame"));
    assert!(!out.exists());
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "temporary directory left behind"
    );
}

#[test]
fn bad_settings_are_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let mut cfg = coarse_pour();
    cfg.seconds = 0.0;
    assert!(matches!(
        simulate(&cfg, &out, &mut |_| {}),
        Err(Error::BadDuration(_))
    ));
    let mut cfg = coarse_pour();
    cfg.scene.fill = 1.0;
    assert!(simulate(&cfg, &out, &mut |_| {})
        .unwrap_err()
        .to_string()
        .contains("fill"));
    let mut cfg = coarse_pour();
    cfg.solver = SolverConfig {
        spacing: -1.0,
        ..cfg.solver
    };
    let e = simulate(&cfg, &out, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("spacing"), "{e}");
    assert!(!out.exists());
    // An existing output is never overwritten (an empty directory may be used).
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    assert!(matches!(
        simulate(&coarse_pour(), &out, &mut |_| {}),
        Err(Error::OutputExists(_))
    ));
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), b"mine");
}

#[test]
fn coarse_dam_break_follows_martin_and_moyce() {
    let reference = dam_break::parse_reference(dam_break::MARTIN_MOYCE_CSV).unwrap();
    let cfg = DamBreakConfig {
        solver: SolverConfig {
            spacing: 0.0057,
            ..Default::default()
        },
        ..Default::default()
    };
    let r = dam_break::run(&cfg, &reference, &mut |_, _| {}).unwrap();
    assert_eq!(r.leaked_particles, 0);
    assert!(
        r.mean_abs_relative_error < 0.15,
        "MARE {}",
        r.mean_abs_relative_error
    );
    // The aligned comparison: its figure is the mean of its own per-T errors, at a delay inside
    // the bound; our front runs ahead of the experiment's (its release took time it did not
    // record), so a strictly positive delay fits strictly better.
    let al = &r.aligned;
    assert_eq!(al.comparison.len(), r.comparison.len());
    let mean = al
        .comparison
        .iter()
        .map(|c| c.relative_error.abs())
        .sum::<f64>()
        / al.comparison.len() as f64;
    assert!((mean - al.mean_abs_relative_error).abs() < 1e-12);
    assert!((0.0..=cfg.max_time_offset_t).contains(&al.offset_t));
    assert!(
        al.offset_t > 0.0 && al.mean_abs_relative_error < 0.8 * r.mean_abs_relative_error,
        "delay {} T: aligned {} plain {}",
        al.offset_t,
        al.mean_abs_relative_error,
        r.mean_abs_relative_error
    );
    // The front advances monotonically and the column drains.
    let s = &r.samples;
    assert!(s.windows(2).all(|w| w[1].1 >= w[0].1 - 0.003));
    assert!(s.last().unwrap().2 < 0.5 * s[0].2, "{:?}", s.last());
    // The check: both figures against their limits, each failure named.
    let loose = dam_break::Limits {
        aligned_max: 1.0,
        plain_max: 1.0,
    };
    assert!(dam_break::judge(&r, loose).passed);
    let v = dam_break::judge(
        &r,
        dam_break::Limits {
            aligned_max: 0.5 * al.mean_abs_relative_error,
            ..loose
        },
    );
    assert!(!v.passed && v.failures.len() == 1 && v.failures[0].contains("time-aligned"));
    let v = dam_break::judge(
        &r,
        dam_break::Limits {
            plain_max: 0.5 * r.mean_abs_relative_error,
            ..loose
        },
    );
    assert!(!v.passed && v.failures.len() == 1 && v.failures[0].contains("plain"));
    let mut judged = r.clone();
    judged.check = Some(dam_break::judge(&r, dam_break::Limits::default()));
    let dir = tempfile::tempdir().unwrap();
    dam_break::write(&judged, dir.path()).unwrap();
    let csv = std::fs::read_to_string(dir.path().join("dam-break.csv")).unwrap();
    assert!(csv.starts_with("t_s,front_m,height_m\n"));
    assert_eq!(csv.lines().count(), s.len() + 1);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("dam-break.json")).unwrap())
            .unwrap();
    assert!(json["a_m"].as_f64().unwrap() > 0.05);
    assert!(json["aligned"]["offset_T"].as_f64().is_some());
    assert_eq!(json["config"]["gate_speed_m_s"], serde_json::Value::Null);
    assert_eq!(json["check"]["limits"]["aligned_max"], 0.03);
    assert_eq!(json["check"]["limits"]["plain_max"], 0.1);
}

#[test]
fn a_solver_config_without_the_surface_fields_reads_as_without_surface_forces() {
    // sim.json's solver as written before surface tension existed.
    let mut v = serde_json::to_value(SolverConfig::default()).unwrap();
    let o = v.as_object_mut().unwrap();
    for k in ["surface_tension", "adhesion", "density"] {
        assert!(o.remove(k).is_some(), "{k} is written");
    }
    let old: SolverConfig = serde_json::from_value(v).unwrap();
    assert_eq!(old.surface_tension, 0.0);
    assert_eq!(old.adhesion, 0.0);
    assert_eq!(old.density, 1000.0);
    // Only the surface tension differs from today's default, which is water's.
    assert_eq!(SolverConfig::default().surface_tension, 0.0728);
    assert_eq!(
        old,
        SolverConfig {
            surface_tension: 0.0,
            ..SolverConfig::default()
        }
    );
    // Bad coefficients are refused by name.
    for (sigma, adhesion, name) in [
        (-0.1f32, 0.0f32, "surface_tension"),
        (f32::NAN, 0.0, "surface_tension"),
        (0.07, -1.0, "adhesion"),
        (0.07, f32::INFINITY, "adhesion"),
    ] {
        let cfg = SolverConfig {
            surface_tension: sigma,
            adhesion,
            ..Default::default()
        };
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains(name), "{e}");
    }
}

#[test]
fn a_droplet_run_measures_its_axes_against_rayleigh() {
    use liquids_sim::droplet::{self, DropletConfig};
    let cfg = DropletConfig {
        radius_m: 0.025,
        periods: 1.5,
        samples_per_period: 16,
        solver: SolverConfig {
            spacing: 0.006,
            surface_tension: 0.0728,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut calls = 0;
    let r = droplet::run(&cfg, &mut |_, _| calls += 1).unwrap();
    assert_eq!(calls, 24);
    assert_eq!(r.samples.len(), 25);
    // Rayleigh's period of the particles' own radius.
    let s = 0.006f32 as f64;
    let radius = (3.0 * r.particles as f64 * s.powi(3) / (4.0 * std::f64::consts::PI)).cbrt();
    assert!((r.radius_m - radius).abs() < 1e-12);
    let t =
        2.0 * std::f64::consts::PI * (1000.0 * radius.powi(3) / (8.0 * 0.0728f32 as f64)).sqrt();
    assert!((r.rayleigh_period_s - t).abs() < 1e-9);
    // The drop starts prolate along x.
    let first = r.samples[0];
    assert!(
        first.axes_m[0] > first.axes_m[1] * 1.1,
        "{:?}",
        first.axes_m
    );
    assert_eq!(r.passed, r.relative_error.is_some_and(|e| e.abs() <= 0.1));
    let dir = tempfile::tempdir().unwrap();
    droplet::write(&r, dir.path()).unwrap();
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("droplet.json")).unwrap()).unwrap();
    for k in [
        "radius_m",
        "sigma_n_m",
        "density_kg_m3",
        "period_s",
        "rayleigh_period_s",
        "relative_error",
    ] {
        assert!(json.get(k).is_some(), "{k}");
    }
    let csv = std::fs::read_to_string(dir.path().join("axes.csv")).unwrap();
    assert_eq!(csv.lines().count(), 26);
    assert!(csv.starts_with("t_s,x_m,y_m,z_m,deformation_m\n"));
    // At the quick preset's 4 mm (a drop of 5 spacings) the period is Rayleigh's within 20 %
    // (13.7 % measured; 3.0 % at the default preset), and no particle leaves the drop.
    let quick = DropletConfig {
        solver: liquids_sim::Preset::Quick.solver(),
        ..DropletConfig::default()
    };
    let q = droplet::run(&quick, &mut |_, _| {}).unwrap();
    let e = q.relative_error.expect("the quick drop oscillates");
    assert!(e.abs() < 0.2, "period off by {e}");
    assert_eq!(q.particles_escaped, 0);
    // Without surface tension there is nothing to measure.
    let mut off = quick.clone();
    off.solver.surface_tension = 0.0;
    let e = droplet::run(&off, &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("surface_tension"), "{e}");
    // A radius under 4 spacings is refused.
    let small = DropletConfig {
        radius_m: 0.02,
        ..cfg
    };
    assert!(droplet::run(&small, &mut |_, _| {})
        .unwrap_err()
        .to_string()
        .contains("radius_m"));
}
