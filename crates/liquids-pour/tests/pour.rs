//! Pouring trials at the quick preset: the oracle controller lands the request, a finished
//! trial is not redone, bad requests are refused.

use liquids_pour::trial::{self, Mode, TrialConfig};
use liquids_scene::{ContainerKind, SceneConfig, Trajectory};
use liquids_sim::Preset;

fn scene(fill: f64) -> SceneConfig {
    SceneConfig {
        source: ContainerKind::Cup,
        target: ContainerKind::Bowl,
        fill,
        trajectory: Trajectory::Slow,
    }
}

#[test]
fn the_oracle_controller_pours_the_request_and_a_finished_trial_is_kept() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = TrialConfig::new(scene(0.6), Preset::Quick, 60.0, Mode::Oracle);
    let out = dir.path().join("trial");
    let r = trial::run(&cfg, &out, &mut trial::oracle).unwrap();
    eprintln!("{r:#?}");
    assert!(
        r.stopped_at_s.is_some() && r.upright_at_s.is_some(),
        "{r:?}"
    );
    assert!(
        r.error_ml.abs() <= 10.0,
        "poured {} of {} ml",
        r.poured_ml,
        r.target_ml
    );
    assert_eq!(r.estimated_ml, r.poured_ml);
    let series = std::fs::read_to_string(out.join("series.csv")).unwrap();
    assert_eq!(series.lines().count(), r.frames + 1);
    assert!(out.join("sim/sim.json").is_file() && out.join("sim/actions.csv").is_file());
    // Finished: the same trial is read back, not redone.
    let t = std::time::Instant::now();
    let again = trial::run(&cfg, &out, &mut trial::oracle).unwrap();
    assert_eq!(
        (again.frames, again.settings.clone()),
        (r.frames, r.settings.clone())
    );
    assert!((again.poured_ml - r.poured_ml).abs() < 1e-9);
    assert!(t.elapsed().as_secs_f64() < 1.0);
}

#[test]
fn requests_beyond_the_source_or_not_positive_are_refused_with_the_capacity() {
    let dir = tempfile::tempdir().unwrap();
    for ml in [0.0, -5.0, 5000.0, f64::NAN] {
        let cfg = TrialConfig::new(scene(0.3), Preset::Quick, ml, Mode::Oracle);
        let e = trial::run(&cfg, &dir.path().join("t"), &mut trial::oracle)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("content") && e.contains(" ml (cup filled to 30 %)"),
            "{e}"
        );
    }
    assert!(!dir.path().join("t").exists());
}

#[test]
fn a_fuller_source_spills_at_a_smaller_tilt() {
    use liquids_scene::Scene;
    for source in [
        ContainerKind::Cup,
        ContainerKind::Bottle,
        ContainerKind::Mug,
    ] {
        let at = |fill: f64| {
            let mut s = scene(fill);
            s.source = source;
            trial::spill_tilt_deg(&Scene::new(s).unwrap(), 0.004)
        };
        let (full, half, low) = (at(0.9), at(0.6), at(0.3));
        assert!(
            0.0 < full && full < half && half < low && low < 150.0,
            "{source}: {full} {half} {low}"
        );
    }
}
