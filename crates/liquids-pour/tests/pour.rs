//! Pouring trials at the quick preset: the oracle controller lands the request, a finished
//! trial is not redone, bad requests are refused; perception in the loop (a tracking network
//! and a volume model fitted on a tiny dataset) renders, streams, estimates and films a
//! trial; networks that cannot pour are refused.

use liquids_data::Target;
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
    let r = trial::run(&cfg, &out, &mut trial::Oracle).unwrap();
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
    let again = trial::run(&cfg, &out, &mut trial::Oracle).unwrap();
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
        let e = trial::run(&cfg, &dir.path().join("t"), &mut trial::Oracle)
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

/// A tracking LSTM-CNN trained 2 iterations (E3, segmented input) on a tiny dataset of 4
/// sequences seen from `s-level-mid`, half held out: `(dataset, run)` under `dir`.
fn tiny_tracking_run(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    use liquids_data::{generate, Experiment, Phase, Shard};
    use liquids_nets::training::{train, TrainConfig};
    use liquids_nets::ModelKind;
    let root = dir.join("data");
    let mut c = liquids_fixtures::dataset();
    c.sim_seconds = 1.0;
    c.sequences = 4;
    c.frames = [20, 28];
    c.width = 40;
    c.height = 32;
    c.negative_share = 0.0;
    c.test_share = 0.5;
    c.grid.views = vec!["s-level-mid".into()];
    generate(&c, &root, Shard::ALL, Phase::All, &mut |_| {}).unwrap();
    let mut t = TrainConfig::paper(
        ModelKind::Lstm,
        Target::Tracking,
        root.clone(),
        Experiment::E3,
    );
    t.iterations = 2;
    t.batch = 1;
    t.unroll = 3;
    t.bptt = 3;
    t.checkpoint_every = 10;
    let run = dir.join("run");
    train(
        Some(&t),
        &run,
        false,
        None,
        &burn::tensor::Device::flex(),
        &mut |_| {},
    )
    .unwrap();
    (root, run)
}

#[test]
fn a_perception_trial_renders_streams_estimates_and_films_the_pour() {
    use liquids_pour::fit::{self, FitConfig};
    use liquids_pour::network::open_network;
    use liquids_pour::perception::{FilterConfig, Perceiver, Watcher};
    use liquids_pour::trial::PerceptionSettings;
    use liquids_pour::volume::{FitOn, VolumeModel};
    let dir = tempfile::tempdir().unwrap();
    let (root, run) = tiny_tracking_run(dir.path());
    let device = burn::tensor::Device::flex();
    let (net, info) = open_network(&run, &device).unwrap();
    assert_eq!(info.input.channels(), 4);
    // The volume model: fitted on the training half and one controlled pour of 1 s (on the
    // first training simulation's scene, rendered as its sequences are), scored on the
    // held-out half.
    let vol = dir.path().join("vol");
    let cfg = FitConfig {
        pours: 1,
        pour_max_seconds: 1.0,
        fit_on: FitOn::Both,
        ..FitConfig::new(root.clone())
    };
    let (mut seen, mut total) = (0, 0);
    let model = fit::fit(&cfg, &net, &info, &device, &vol, &mut |d, t| {
        (seen, total) = (d, t)
    })
    .unwrap();
    assert_eq!(model.view().to_string(), "s-level-mid");
    assert_eq!((model.render.width, model.render.height), (40, 32));
    // Every sequence, and the pour's simulation, render and stream.
    assert_eq!(
        (seen, total),
        (model.train.sequences + model.heldout.sequences + 2, seen)
    );
    assert_eq!(model.heldout.frames, 8 * model.heldout.sequences);
    assert!(model.train.frames > 0);
    // The held-out error is the mean over the held-out frames of frames.csv (to its 3 decimals).
    let csv = std::fs::read_to_string(vol.join("frames.csv")).unwrap();
    let errors: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|c| c[0] == "test")
        .map(|c| (c[5].parse::<f64>().unwrap() - c[4].parse::<f64>().unwrap()).abs())
        .collect();
    assert_eq!(errors.len(), model.heldout.frames);
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    assert!(
        (mean - model.heldout.mean_abs_error_ml).abs() < 2e-3,
        "{mean} against {}",
        model.heldout.mean_abs_error_ml
    );
    let pours = model.pours.as_ref().unwrap();
    assert_eq!((pours.train.sequences, pours.heldout.sequences), (1, 0));
    assert_eq!(pours.cross_pair.as_ref().map(|c| c.sequences), Some(1));
    assert_eq!(
        model.sequences.train.sequences + 1,
        model.train.sequences,
        "the training figures hold the sequences and the pour"
    );
    // 1 s at 30 frames/s: the simulation's 30 frames, every one rendered and scored.
    assert_eq!(pours.train.frames, 30);
    let pour = vol.join("pours/000");
    assert!(pour.join("pour.json").is_file() && pour.join("seq/meta.json").is_file());
    // A model fitted on what it does not have is refused.
    let none = FitConfig {
        pours: 0,
        fit_on: FitOn::Pours,
        ..FitConfig::new(root.clone())
    };
    let err = fit::fit(
        &none,
        &net,
        &info,
        &device,
        &dir.path().join("vol0"),
        &mut |_, _| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("nothing to fit on"), "{err}");
    // Read back the same (its floats to the last digit serde_json parses them).
    let back = VolumeModel::read(&vol).unwrap();
    assert_eq!(
        (
            &back.network,
            &back.render,
            &back.features,
            &back.train_sims
        ),
        (
            &model.network,
            &model.render,
            &model.features,
            &model.train_sims
        )
    );
    let f = vec![0.3; model.features.len()];
    assert!((back.predict(&f) - model.predict(&f)).abs() <= 1e-9 * (1.0 + model.predict(&f)));
    let csv = std::fs::read_to_string(vol.join("frames.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + model.train.frames + model.heldout.frames
    );
    // A perception trial of at most 1 s: rendered, streamed and estimated frame by frame.
    let mut cfg = TrialConfig::new(scene(0.6), Preset::Quick, 60.0, Mode::Perception);
    cfg.max_seconds = 1.0;
    cfg.perception = Some(PerceptionSettings {
        checkpoint: info.weights.clone(),
        volume_model: vol.clone(),
        view: model.view(),
        filter: FilterConfig::default(),
    });
    let sim = cfg.sim_config();
    let perceiver = Perceiver::new(
        &net,
        &info,
        &model,
        liquids_scene::Scene::new(cfg.scene).unwrap(),
        Some(model.view()),
        FilterConfig::default(),
        (sim.solver.spacing, sim.fps, sim.frames()),
        &device,
    )
    .unwrap();
    let out = dir.path().join("trial");
    let mut watcher = Watcher::new(perceiver, &out, true, cfg.target_ml, sim.fps).unwrap();
    let r = trial::run(&cfg, &out, &mut watcher).unwrap();
    assert_eq!((r.mode, r.frames), (Mode::Perception, sim.frames()));
    let cost = r.cost.unwrap();
    assert!(
        cost.perception.rgb_s > 0.0 && cost.perception.network_s > 0.0,
        "{cost:?}"
    );
    assert!(
        cost.simulate_s > 0.0 && cost.total_s >= cost.simulate_s,
        "{cost:?}"
    );
    let series = std::fs::read_to_string(out.join("series.csv")).unwrap();
    assert_eq!(series.lines().count(), r.frames + 1);
    let last: Vec<&str> = series.lines().last().unwrap().split(',').collect();
    assert!((last[4].parse::<f64>().unwrap() - r.estimated_ml).abs() < 1e-3);
    // The video: an MP4 with ffmpeg, else its frames.
    let frames = out.join("pour");
    assert!(
        out.join("pour.mp4").is_file()
            || std::fs::read_dir(&frames).map_or(0, |d| d.count()) == r.frames,
        "no video in {}",
        out.display()
    );
    assert!(!out.join(".video.frames").exists());
}

#[test]
fn networks_that_cannot_pour_are_refused_by_what_they_lack() {
    use liquids_nets::training::TrainConfig;
    use liquids_nets::ModelKind;
    let dir = tempfile::tempdir().unwrap();
    for (kind, task, says) in [
        (ModelKind::Lstm, Target::Detection, "detection network"),
        (ModelKind::MfCnn, Target::Both, "window model"),
    ] {
        let run = dir.path().join(format!("{kind}-{task}"));
        std::fs::create_dir_all(&run).unwrap();
        let c = TrainConfig::paper(kind, task, dir.path().into(), liquids_data::Experiment::E4);
        std::fs::write(run.join("config.json"), serde_json::to_string(&c).unwrap()).unwrap();
        let e = liquids_pour::network::open_network(&run, &burn::tensor::Device::flex())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains(says), "{e}");
    }
    let e = liquids_pour::network::open_network(dir.path(), &burn::tensor::Device::flex())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("config.json"), "{e}");
}
