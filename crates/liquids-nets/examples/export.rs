//! Writes our networks' weights, an input and our logits for `torch_nets.py check`:
//!
//! ```sh
//! cargo run --release -p liquids-nets --example export -- DIR
//! python torch_nets.py check --model cnn --weights DIR/cnn.safetensors --input DIR/cnn.input.npy --logits DIR/cnn.logits.npy
//! python torch_nets.py check --model mfcnn --window 4 --weights DIR/mfcnn.safetensors ...
//! python torch_nets.py check --model lstm --layers 3 --weights DIR/lstm.safetensors ...
//! ```
//!
//! With `--size H W` the input is `H x W` (default 36 x 44); with `--weights FILE` (repeated,
//! one per model: our `weights.safetensors` or torch_nets.py's) the named models use those
//! trained weights, their configuration read from the file (`torch_nets.py check` then needs
//! the matching `--window` / `--layers`).

use std::path::PathBuf;

use burn::tensor::{Device, Distribution, Tensor};
use liquids_nets::{checkpoint, npy, ModelKind, Net, NetConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let usage = "usage: export DIR [--size H W] [--weights FILE]...";
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().ok_or(usage)?);
    let (mut h, mut w) = (36, 44);
    let mut trained = Vec::new();
    while let Some(a) = args.next() {
        match a.as_str() {
            "--size" => {
                h = args.next().ok_or(usage)?.parse()?;
                w = args.next().ok_or(usage)?.parse()?;
            }
            "--weights" => trained.push(PathBuf::from(args.next().ok_or(usage)?)),
            _ => return Err(usage.into()),
        }
    }
    std::fs::create_dir_all(&dir)?;
    let dev = Device::flex();
    dev.seed(7);
    for (name, cfg) in [
        (
            "cnn",
            NetConfig {
                kind: ModelKind::Cnn,
                channels: 3,
                layers: 5,
                window: 32,
            },
        ),
        (
            "mfcnn",
            NetConfig {
                kind: ModelKind::MfCnn,
                channels: 3,
                layers: 5,
                window: 4,
            },
        ),
        (
            "lstm",
            NetConfig {
                kind: ModelKind::Lstm,
                channels: 3,
                layers: 3,
                window: 32,
            },
        ),
    ] {
        let mut net = cfg.init(&dev);
        for path in &trained {
            let loaded = checkpoint::load(path, None, None, &dev)?;
            if loaded.kind() == cfg.kind {
                println!("{name}: weights of {}", path.display());
                net = loaded;
            }
        }
        let (shape, logits): (Vec<usize>, Tensor<4>) = match &net {
            Net::Cnn(m) => {
                let x = Tensor::<4>::random([2, 3, h, w], Distribution::Default, &dev);
                npy::write(
                    &dir.join(format!("{name}.input.npy")),
                    &x.dims(),
                    &x.to_data().try_to_vec::<f32>()?,
                )?;
                let y = m.forward(x);
                (y.dims().to_vec(), y)
            }
            Net::MfCnn(m) => {
                let x = Tensor::<5>::random([1, m.window(), 3, h, w], Distribution::Default, &dev);
                npy::write(
                    &dir.join(format!("{name}.input.npy")),
                    &x.dims(),
                    &x.to_data().try_to_vec::<f32>()?,
                )?;
                let y = m.forward(x);
                (y.dims().to_vec(), y)
            }
            Net::Lstm(m) => {
                let x = Tensor::<5>::random([3, 2, 3, h, w], Distribution::Default, &dev);
                npy::write(
                    &dir.join(format!("{name}.input.npy")),
                    &x.dims(),
                    &x.to_data().try_to_vec::<f32>()?,
                )?;
                let y = m.forward(x, None);
                let d = y.dims();
                (d.to_vec(), y.reshape([d[0] * d[1], d[2], d[3], d[4]]))
            }
        };
        npy::write(
            &dir.join(format!("{name}.logits.npy")),
            &shape,
            &logits.to_data().try_to_vec::<f32>()?,
        )?;
        checkpoint::save(&net, &dir.join(format!("{name}.safetensors")))?;
        println!("wrote {name}");
    }
    Ok(())
}
