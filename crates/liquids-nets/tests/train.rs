//! Training at a tiny size: the loss falls, liquid is found, resuming is exact.

use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};
use liquids_data::reader::{Dataset, FrameDataset, Input};
use liquids_data::Target;
use liquids_data::{generate, Experiment, Part, Phase, Shard};
use liquids_nets::checkpoint;
use liquids_nets::model::{ModelKind, Net};
use liquids_nets::run_dir::{InitRecord, Metric, RunDir};
use liquids_nets::training::{train, TrainConfig};

/// The shared tiny dataset, made for learning: one 1.2-s pour at 7 mm, two sequences of 10
/// frames at 40x32 with liquid, all for training.
fn tiny_dataset(root: &Path) {
    let mut c = liquids_fixtures::dataset();
    c.scenes = vec!["cup-bowl-90-fast".into()];
    c.sim_spacing = Some(0.007);
    c.sim_seconds = 1.2;
    c.sequences = 2;
    c.frames = [24, 34];
    c.width = 40;
    c.height = 32;
    c.negative_share = 0.0;
    c.test_share = 0.0;
    c.grid.views = vec!["s-level-near".into()];
    generate(&c, root, Shard::ALL, Phase::All, &mut |_| {}).unwrap();
}

fn config(kind: ModelKind, root: &Path, iterations: usize) -> TrainConfig {
    let mut c = TrainConfig::paper(kind, Target::Both, root.to_path_buf(), Experiment::E1);
    c.iterations = iterations;
    c.batch = match kind {
        ModelKind::Cnn => 4,
        _ => 1,
    };
    c.net.window = 3;
    c.unroll = 4;
    c.bptt = 2;
    c.lr = 2e-3;
    c.checkpoint_every = 10;
    c
}

fn losses(run: &Path) -> Vec<f64> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Metric>(l).unwrap().loss)
        .collect()
}

/// F1 of liquid at slack `s` pixels over frames: predicted pixels near a true one, and true
/// pixels near a predicted one (Chebyshev neighbourhood, brute force at this size).
fn slack_f1(pred: &[Vec<u8>], truth: &[Vec<u8>], w: usize, h: usize, s: i64) -> f64 {
    let near = |m: &[u8], x: i64, y: i64| {
        (-s..=s).any(|dy| {
            (-s..=s).any(|dx| {
                let (u, v) = (x + dx, y + dy);
                u >= 0
                    && v >= 0
                    && u < w as i64
                    && v < h as i64
                    && m[(v * w as i64 + u) as usize] == 1
            })
        })
    };
    let (mut tp_p, mut np, mut tp_r, mut nt) = (0usize, 0usize, 0usize, 0usize);
    for (p, t) in pred.iter().zip(truth) {
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let i = (y * w as i64 + x) as usize;
                if p[i] == 1 {
                    np += 1;
                    tp_p += near(t, x, y) as usize;
                }
                if t[i] == 1 {
                    nt += 1;
                    tp_r += near(p, x, y) as usize;
                }
            }
        }
    }
    let (pr, rc) = (
        tp_p as f64 / np.max(1) as f64,
        tp_r as f64 / nt.max(1) as f64,
    );
    if pr + rc == 0.0 {
        0.0
    } else {
        2.0 * pr * rc / (pr + rc)
    }
}

#[test]
fn the_cnn_learns_to_find_liquid_and_resuming_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    tiny_dataset(&data);
    let dev = Device::flex();
    let run = dir.path().join("run");
    let cfg = config(ModelKind::Cnn, &data, 150);
    train(Some(&cfg), &run, false, None, &dev, &mut |_| {}).unwrap();
    let l = losses(&run);
    assert_eq!(l.len(), 150);
    let (a, b): (f64, f64) = (
        l[..10].iter().sum::<f64>() / 10.0,
        l[140..].iter().sum::<f64>() / 10.0,
    );
    assert!(b < 0.7 * a, "loss {a} -> {b}");
    // Liquid F1 at slack 2 on the training frames, vs 0 for predicting no liquid.
    let net = checkpoint::load(
        &run.join("checkpoints/00000150/weights.safetensors"),
        None,
        None,
        &dev,
    )
    .unwrap();
    let Net::Cnn(m) = &net else { panic!() };
    let ds = Dataset::open(&data).unwrap();
    let frames = FrameDataset::new(
        &ds,
        &ds.split(Experiment::E1, Part::Train),
        Input::Rgb,
        Target::Tracking,
        None,
        0,
    );
    let (mut pred, mut truth) = (Vec::new(), Vec::new());
    for i in 0..frames.len() {
        let s = frames.get(i).unwrap();
        let x = Tensor::<4>::from_data(TensorData::new(s.input.clone(), [1, 3, 32, 40]), &dev);
        let y = m.forward(x).to_data().try_to_vec::<f32>().unwrap();
        let n = 32 * 40;
        pred.push((0..n).map(|p| (y[n + p] > y[p]) as u8).collect());
        truth.push(s.target.clone());
    }
    let f1 = slack_f1(&pred, &truth, 40, 32, 2);
    assert!(
        truth.iter().flatten().any(|&t| t == 1),
        "the tiny dataset has liquid"
    );
    assert!(f1 > 0.3, "F1 at slack 2 = {f1}");

    // Stop at 20 and resume to 40: the same losses as one run of 40, augmented (each
    // item's mirror and colour drawn from its reader position, so a resumed run draws the same).
    let augmented = |iterations| {
        let mut c = config(ModelKind::Cnn, &data, iterations);
        c.augment = liquids_data::Augment {
            flip: true,
            colour: 0.2,
            ..liquids_data::Augment::default()
        };
        c
    };
    let straight = dir.path().join("straight");
    train(
        Some(&augmented(40)),
        &straight,
        false,
        None,
        &dev,
        &mut |_| {},
    )
    .unwrap();
    let split = dir.path().join("split");
    train(Some(&augmented(20)), &split, false, None, &dev, &mut |_| {}).unwrap();
    train(None, &split, true, Some(40), &dev, &mut |_| {}).unwrap();
    assert_eq!(losses(&straight), losses(&split));
    assert_eq!(
        std::fs::read(straight.join("checkpoints/00000040/weights.safetensors")).unwrap(),
        std::fs::read(split.join("checkpoints/00000040/weights.safetensors")).unwrap()
    );
    // A second run into the same directory is refused.
    let e = train(Some(&cfg), &run, false, None, &dev, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("already holds a run"), "{e}");
}

#[test]
fn the_mfcnn_and_lstm_train_and_the_lstm_starts_from_a_cnn() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    tiny_dataset(&data);
    let dev = Device::flex();
    for kind in [ModelKind::MfCnn, ModelKind::Lstm] {
        let run = dir.path().join(kind.name());
        train(
            Some(&config(kind, &data, 40)),
            &run,
            false,
            None,
            &dev,
            &mut |_| {},
        )
        .unwrap();
        let l = losses(&run);
        let (a, b): (f64, f64) = (
            l[..8].iter().sum::<f64>() / 8.0,
            l[32..].iter().sum::<f64>() / 8.0,
        );
        assert!(b < a, "{kind}: loss {a} -> {b}");
    }
    // LSTM-CNN initialised from the CNN's trunk.
    let cnn = dir.path().join("cnn");
    train(
        Some(&config(ModelKind::Cnn, &data, 10)),
        &cnn,
        false,
        None,
        &dev,
        &mut |_| {},
    )
    .unwrap();
    let mut c = config(ModelKind::Lstm, &data, 1);
    c.init = Some(cnn.clone());
    let run = dir.path().join("lstm-from-cnn");
    train(Some(&c), &run, false, None, &dev, &mut |_| {}).unwrap();
    assert!(run
        .join("checkpoints/00000001/weights.safetensors")
        .exists());
    // It records the weights it started from: the CNN's latest, by content.
    let record = RunDir::new(&run)
        .init_record()
        .unwrap()
        .expect("RUN/init.json");
    assert_eq!(
        record.weights,
        cnn.join("checkpoints/00000010/weights.safetensors")
    );
    assert_eq!(record, InitRecord::of(&cnn).unwrap());
    assert_eq!(record.sha256.len(), 64);
    // The CNN trained on: its latest weights are others, and the record says so.
    train(None, &cnn, true, Some(12), &dev, &mut |_| {}).unwrap();
    assert_ne!(InitRecord::of(&cnn).unwrap().sha256, record.sha256);
    // A run from scratch has no record.
    assert_eq!(RunDir::new(&cnn).init_record().unwrap(), None);
}

/// burn's `wgpu` backend, on whatever Vulkan device the machine has (Mesa's lavapipe on a CPU
/// machine: Debian `mesa-vulkan-drivers`), against `flex`. Built with `--features wgpu`.
#[cfg(feature = "wgpu")]
mod wgpu {
    use super::*;
    use liquids_nets::weights;

    /// The wgpu device, or why there is none (no adapter: burn panics while it looks for one).
    fn wgpu_device() -> Result<Device, String> {
        let probe = std::panic::catch_unwind(|| {
            let dev = Device::wgpu(burn::tensor::DeviceKind::DefaultDevice);
            let t = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, 2.0], [2]), &dev);
            let v = (t * 2.0).into_data().try_to_vec::<f32>().unwrap();
            (dev, v)
        });
        match probe {
            Ok((dev, v)) if v == [2.0, 4.0] => Ok(dev),
            Ok((_, v)) => Err(format!("the wgpu device computed 2 x [1, 2] = {v:?}")),
            Err(p) => Err(p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "no adapter".into())),
        }
    }

    fn weights_at(run: &Path, iteration: usize) -> weights::Weights {
        weights::read(&run.join(format!("checkpoints/{iteration:08}/weights.safetensors")))
            .unwrap()
            .0
    }

    #[test]
    fn the_cnn_and_lstm_train_alike_on_wgpu_and_flex_from_the_same_weights() {
        let gpu = match wgpu_device() {
            Ok(d) => d,
            Err(why) => {
                assert!(
                    std::env::var_os("LIQUIDS_REQUIRE_WGPU").is_none(),
                    "LIQUIDS_REQUIRE_WGPU is set but there is no wgpu device: {why}"
                );
                eprintln!(
                    "skipped: no wgpu device ({why}); install Mesa's lavapipe \
                     (Debian mesa-vulkan-drivers) to run this test"
                );
                return;
            }
        };
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        tiny_dataset(&data);
        let iterations = 4;
        for kind in [ModelKind::Cnn, ModelKind::Lstm] {
            let mut cfg = config(kind, &data, iterations);
            cfg.checkpoint_every = iterations;
            // A gentle rate: at the tiny test's 2e-3 the third step overshoots, and the
            // comparison would measure the overshoot's amplification of rounding.
            cfg.lr = 5e-4;
            // One set of starting weights for both devices (each device has its own generator).
            let start = dir.path().join(format!("{kind}-start.safetensors"));
            let cpu = Device::flex();
            cpu.seed(7);
            checkpoint::save(&cfg.net.init(&cpu), &start).unwrap();
            cfg.init = Some(start);
            let (cpu_run, gpu_run) = (
                dir.path().join(format!("{kind}-flex")),
                dir.path().join(format!("{kind}-wgpu")),
            );
            train(
                Some(&cfg),
                &cpu_run,
                false,
                None,
                &Device::flex(),
                &mut |_| {},
            )
            .unwrap();
            train(Some(&cfg), &gpu_run, false, None, &gpu, &mut |_| {}).unwrap();
            let (lc, lg) = (losses(&cpu_run), losses(&gpu_run));
            assert_eq!(lc.len(), iterations);
            for (k, (a, b)) in lc.iter().zip(&lg).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-4 * a.abs().max(1e-3),
                    "{kind}: loss at iteration {} is {a} on flex, {b} on wgpu",
                    k + 1
                );
            }
            let (wc, wg) = (
                weights_at(&cpu_run, iterations),
                weights_at(&gpu_run, iterations),
            );
            assert_eq!(wc.keys().collect::<Vec<_>>(), wg.keys().collect::<Vec<_>>());
            // Adam moves each weight by about lr per iteration whatever its gradient's size, so
            // where a gradient is near 0, rounding can flip a step: the bound on any one weight
            // is lr x iterations. The updates as a whole must agree closely.
            let w0 = weights::read(cfg.init.as_ref().unwrap()).unwrap().0;
            let (mut worst, mut diff2, mut moved2) = ((0.0f32, String::new()), 0.0f64, 0.0f64);
            for (name, a) in &wc {
                let (b, s) = (&wg[name], &w0[name]);
                assert_eq!(a.shape, b.shape, "{kind}: {name}");
                for ((x, y), z) in a.values.iter().zip(&b.values).zip(&s.values) {
                    let d = (x - y).abs();
                    if d > worst.0 {
                        worst = (d, name.clone());
                    }
                    diff2 += (d as f64).powi(2);
                    moved2 += ((x - z) as f64).powi(2);
                }
            }
            let relative = (diff2 / moved2).sqrt();
            eprintln!(
                "{kind}: losses {lc:?} (flex) vs {lg:?} (wgpu); the updates differ by {relative:.2e} \
                 of their size; the largest weight difference {} in {}",
                worst.0, worst.1
            );
            assert!(
                relative <= 5e-3,
                "{kind}: the weights' updates differ by {relative} of their size"
            );
            assert!(
                worst.0 <= cfg.lr as f32 * iterations as f32,
                "{kind}: weights differ by {} in {} after {iterations} iterations",
                worst.0,
                worst.1
            );
        }
    }
}
