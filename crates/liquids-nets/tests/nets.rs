//! Integration tests: the networks against the PyTorch reference's own exports, checkpoints,
//! and bad input.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use liquids_nets::model::{ModelKind, Net};
use liquids_nets::{checkpoint, npy, weights, NetConfig};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Runs the fixture `name` (weights, input, logits from `torch_nets.py export`) and returns
/// the largest logit difference.
fn run_fixture(name: &str, kind: ModelKind) -> f32 {
    let dev = Device::flex();
    let net = checkpoint::load(
        &data(&format!("{name}.safetensors")),
        None,
        Some(kind),
        &dev,
    )
    .unwrap();
    let (shape, x) = npy::read(&data(&format!("{name}.safetensors.input.npy"))).unwrap();
    let (lshape, want) = npy::read(&data(&format!("{name}.safetensors.logits.npy"))).unwrap();
    let got: Vec<f32> = match (&net, shape.len()) {
        (Net::Cnn(m), 4) => {
            let s: [usize; 4] = shape.try_into().unwrap();
            let y = m.forward(Tensor::from_data(TensorData::new(x, s), &dev));
            assert_eq!(y.dims().to_vec(), lshape);
            y.to_data().try_to_vec::<f32>().unwrap()
        }
        (Net::MfCnn(m), 5) => {
            let s: [usize; 5] = shape.try_into().unwrap();
            let y = m.forward(Tensor::from_data(TensorData::new(x, s), &dev));
            assert_eq!(y.dims().to_vec(), lshape);
            y.to_data().try_to_vec::<f32>().unwrap()
        }
        (Net::Lstm(m), 5) => {
            let s: [usize; 5] = shape.try_into().unwrap();
            let y = m.forward(Tensor::from_data(TensorData::new(x, s), &dev), None);
            assert_eq!(y.dims().to_vec(), lshape);
            y.to_data().try_to_vec::<f32>().unwrap()
        }
        _ => panic!("fixture {name} does not fit {kind}"),
    };
    let scale = want.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    max_abs_diff(&got, &want) / scale
}

#[test]
fn all_three_networks_reproduce_the_pytorch_logits() {
    for (name, kind) in [
        ("cnn", ModelKind::Cnn),
        ("mfcnn", ModelKind::MfCnn),
        ("lstm", ModelKind::Lstm),
        ("lstm4", ModelKind::Lstm),
    ] {
        let d = run_fixture(name, kind);
        eprintln!("{name}: max |logit difference| / max(1, |logit|) = {d:e}");
        assert!(
            d <= 1e-4,
            "{name}: max |logit difference| {d:e} (relative to max(1, |logit|))"
        );
    }
}

#[test]
fn kinds_are_inferred_from_reference_files_and_round_trip_through_our_checkpoints() {
    let dev = Device::flex();
    for (name, kind, layers, window) in [
        ("cnn", ModelKind::Cnn, 5, 32),
        ("mfcnn", ModelKind::MfCnn, 3, 4),
        ("lstm", ModelKind::Lstm, 3, 32),
    ] {
        let net =
            checkpoint::load(&data(&format!("{name}.safetensors")), None, None, &dev).unwrap();
        let cfg = net.config();
        assert_eq!(
            (cfg.kind, cfg.layers, cfg.window),
            (kind, layers, window),
            "{name}"
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ours.safetensors");
        checkpoint::save(&net, &p).unwrap();
        let (ours, meta) = weights::read(&p).unwrap();
        let (theirs, _) = weights::read(&data(&format!("{name}.safetensors"))).unwrap();
        assert_eq!(
            ours, theirs,
            "{name}: same names, shapes and values as the reference"
        );
        assert_eq!(meta["liquids.kind"], kind.name());
        // A checkpoint that contradicts the requested configuration is refused.
        let other = NetConfig {
            kind: ModelKind::Cnn,
            ..cfg.clone()
        };
        if kind != ModelKind::Cnn {
            let e = checkpoint::load(&p, Some(&other), None, &dev)
                .unwrap_err()
                .to_string();
            assert!(e.contains("ours.safetensors"), "{e}");
        }
    }
}

#[test]
fn checkpoints_with_missing_extra_or_misshaped_tensors_name_them() {
    let dir = tempfile::tempdir().unwrap();
    let (mut w, meta) = weights::read(&data("cnn.safetensors")).unwrap();
    w.remove("fc2.bias");
    w.insert(
        "extra.weight".into(),
        weights::Named {
            shape: vec![1],
            values: vec![0.0],
        },
    );
    if let Some(t) = w.get_mut("fc1.weight") {
        t.shape = vec![64, 16, 1, 1];
        t.values.truncate(64 * 16);
    }
    let p = dir.path().join("bad.safetensors");
    weights::write(&p, &w, meta).unwrap();
    let e = checkpoint::load(&p, None, Some(ModelKind::Cnn), &Device::flex())
        .unwrap_err()
        .to_string();
    for needle in [
        "bad.safetensors",
        "missing fc2.bias",
        "unexpected extra.weight",
        "fc1.weight is [64, 16, 1, 1]",
    ] {
        assert!(e.contains(needle), "{needle} not in: {e}");
    }
    // Non-finite weights (a diverged run) are refused at load, naming the tensor.
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let (mut w, meta) = weights::read(&data("cnn.safetensors")).unwrap();
        if let Some(t) = w.get_mut("trunk.convs.1.weight") {
            t.values[7] = bad;
        }
        weights::write(&p, &w, meta).unwrap();
        let e = checkpoint::load(&p, None, None, &Device::flex())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.safetensors")
                && e.contains("trunk.convs.1.weight")
                && e.contains("index 7"),
            "{e}"
        );
    }
    std::fs::write(&p, b"garbage").unwrap();
    assert!(checkpoint::load(&p, None, None, &Device::flex())
        .unwrap_err()
        .to_string()
        .contains("bad.safetensors"));
}

#[test]
fn streaming_equals_the_batch_networks() {
    use liquids_nets::inference::{LstmStream, MfStream};
    let dev = Device::flex();
    // LSTM: stepping frame by frame gives the sequence forward's logits.
    let net = checkpoint::load(&data("lstm.safetensors"), None, None, &dev).unwrap();
    let Net::Lstm(m) = &net else { panic!() };
    let (shape, x) = npy::read(&data("lstm.safetensors.input.npy")).unwrap();
    let s: [usize; 5] = shape.clone().try_into().unwrap();
    let xt = Tensor::<5>::from_data(TensorData::new(x, s), &dev);
    let whole = m
        .forward(xt.clone(), None)
        .to_data()
        .try_to_vec::<f32>()
        .unwrap();
    let mut stream = LstmStream::new(m);
    let mut steps = Vec::new();
    for t in 0..s[0] {
        let f = xt
            .clone()
            .slice(burn::tensor::s![t..t + 1, .., .., .., ..])
            .reshape([s[1], s[2], s[3], s[4]]);
        steps.extend(stream.push(f).to_data().try_to_vec::<f32>().unwrap());
    }
    assert!(max_abs_diff(&whole, &steps) < 1e-5);
    // MF-CNN: the streamed window ending at frame T equals the batch forward on that window.
    let net = checkpoint::load(&data("mfcnn.safetensors"), None, None, &dev).unwrap();
    let Net::MfCnn(m) = &net else { panic!() };
    let (shape, x) = npy::read(&data("mfcnn.safetensors.input.npy")).unwrap();
    let s: [usize; 5] = shape.try_into().unwrap();
    let xt = Tensor::<5>::from_data(TensorData::new(x, s), &dev);
    let want = m.forward(xt.clone()).to_data().try_to_vec::<f32>().unwrap();
    let mut stream = MfStream::new(m);
    let mut last = Vec::new();
    for t in 0..s[1] {
        let f = xt
            .clone()
            .slice(burn::tensor::s![.., t..t + 1, .., .., ..])
            .reshape([s[0], s[2], s[3], s[4]]);
        last = stream.push(f).to_data().try_to_vec::<f32>().unwrap();
    }
    assert!(max_abs_diff(&want, &last) < 1e-5);
}

#[test]
fn wrong_channels_or_too_small_inputs_are_refused_clearly() {
    use liquids_nets::inference::image_tensor;
    let dev = Device::flex();
    let cfg = NetConfig::default();
    let e = image_tensor(&cfg, 4, 30, 40, vec![0.0; 4 * 30 * 40], &dev)
        .unwrap_err()
        .to_string();
    assert!(e.contains("4 channels") && e.contains("takes 3"), "{e}");
    let e = image_tensor(&cfg, 3, 4, 40, vec![0.0; 3 * 4 * 40], &dev)
        .unwrap_err()
        .to_string();
    assert!(e.contains("too small"), "{e}");
    assert!(image_tensor(&cfg, 3, 30, 40, vec![0.0; 3 * 30 * 40], &dev).is_ok());
}
