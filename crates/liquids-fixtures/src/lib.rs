//! The `tiny` fixtures of the liquids tests, in one place: a coarse pour simulated in about a
//! second, a dataset of a few small sequences, and an experiment that trains for three
//! iterations. Tests start from these and change, in the test, only what the test is about.
//!
//! A dev-dependency of the crates' `tests/` only: library code carries no test-only presets.

#[cfg(test)]
mod imports;

use std::path::Path;

use liquids_data::DatasetConfig;
use liquids_eval::experiment::{ExperimentPreset, Iterations};
use liquids_scene::{ContainerKind, SceneConfig, Trajectory};
use liquids_sim::{simulate, Preset, SimConfig};

/// Particle spacing of the tiny simulations (m): coarse, so a second of pour simulates in
/// about a second on 2 cores.
pub const SPACING_M: f32 = 0.008;

/// A 60 % cup poured fast into a bowl at the quick preset with 8 mm particles, for `seconds`
/// seconds (s).
pub fn sim_config(seconds: f64) -> SimConfig {
    let scene = SceneConfig {
        source: ContainerKind::Cup,
        target: ContainerKind::Bowl,
        fill: 0.6,
        trajectory: Trajectory::Fast,
    };
    let mut cfg = SimConfig::new(scene, Preset::Quick);
    cfg.solver.spacing = SPACING_M;
    cfg.seconds = seconds;
    cfg
}

/// Simulates `cfg` into the simulation directory `dir`; panics (failing the test) on error.
pub fn simulate_into(cfg: &SimConfig, dir: &Path) {
    if let Err(e) = simulate(cfg, dir, &mut |_| {}) {
        panic!("simulating the fixture into {}: {e}", dir.display());
    }
}

/// Two coarse simulations (cup and mug into a bowl, 0.3 s), 6 sequences of 3 frames
/// (frames 4..7) at 48x36 and 1 sample per pixel, seen from three views; a fifth negative,
/// half the simulations held out for testing.
pub fn dataset() -> DatasetConfig {
    let mut c = match DatasetConfig::preset("quick") {
        Ok(c) => c,
        Err(e) => panic!("the quick dataset preset: {e}"),
    };
    c.name = "tiny".into();
    c.scenes = vec!["cup-bowl-90-fast".into(), "mug-bowl-90-fast".into()];
    c.sim_spacing = Some(SPACING_M);
    c.sim_seconds = 0.3;
    c.sequences = 6;
    c.frames = [4, 7];
    c.width = 48;
    c.height = 36;
    c.spp = 1;
    c.negative_share = 0.2;
    c.test_share = 0.5;
    c.grid.views = vec![
        "s-level-mid".into(),
        "n-level-near".into(),
        "e-down-mid".into(),
    ];
    c
}

/// The tiny experiment: [`dataset`] lengthened to 1 s of pour and 8 sequences of 8 frames at
/// 40x32 (all with liquid), two views; 3 training iterations per network (4 for the CNNs),
/// the init chain on, standard's cosine schedule and augmentation, the LSTM-CNNs' fitted start (`distil`), scored on the held-out subset at iteration 2 and at the end.
pub fn experiment() -> ExperimentPreset {
    let mut d = dataset();
    d.sim_seconds = 1.0;
    d.sequences = 8;
    d.frames = [20, 28];
    d.width = 40;
    d.height = 32;
    d.negative_share = 0.0;
    d.grid.views = vec!["s-level-mid".into(), "n-level-far".into()];
    ExperimentPreset {
        name: "tiny".into(),
        dataset: d,
        iterations: Iterations {
            detection_cnn: 4,
            tracking_cnn: 4,
            ..Iterations::all(3)
        },
        detection_loss: Some(liquids_nets::loss::LossWeights {
            positive: 1.0,
            negative: 0.3,
        }),
        init_chain: true,
        tracking_chain: true,
        cnn_batch: 2,
        window: 2,
        detection_unroll: 3,
        tracking_unroll: 3,
        bptt: None,
        e4_detection_unroll: true,
        eval_every: Some(2),
        lstm_batch: 1,
        lr: 1e-3,
        init_lr: Some(5e-4),
        init_trunk_lr: Some(0.0),
        lr_schedule: liquids_nets::training::LrSchedule::Cosine,
        lstm_start: liquids_nets::training::LstmStart::Distil,
        augment: liquids_data::Augment {
            flip: true,
            colour: 0.2,
            ..liquids_data::Augment::default()
        },
    }
}
