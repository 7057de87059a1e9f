//! The init chain: a run started from another's weights (`init`), by name where the shapes
//! agree, the MF-CNN's fusion layer from a CNN's first 1x1 layer.

use std::path::{Path, PathBuf};

use crate::checkpoint;
use crate::model::Net;
use crate::run_dir::resolve;
use crate::weights::{Named, Weights};
use crate::{Error, Result};

/// Weights to start from (a weights file, a checkpoint or a run: [`resolve`]), and the file
/// they were read from.
pub(crate) fn init_weights(path: &Path) -> Result<(Weights, PathBuf)> {
    let file = resolve(path)?.weights;
    let (w, _) = crate::weights::read(&file)?;
    Ok((w, file))
}

/// Loads into `net` every tensor of `w` whose name and shape it has; the number loaded.
///
/// An MF-CNN started from a CNN also takes the CNN's first 1x1 layer, as the slice of its own
/// (over the window's concatenated features) that reads the last frame, the one it predicts,
/// with zeros for the other frames: it starts as exactly the CNN applied to the last frame
/// (Net2Net's function-preserving initialisation, Chen et al. 2016), and learns from there
/// what the earlier frames add, instead of starting its fusion layer at random below the CNN
/// it came from.
pub(crate) fn init_from(net: Net, w: &Weights, file: &Path) -> Result<(Net, usize)> {
    let have = checkpoint::weights_of(&net);
    let mut usable: Weights = w
        .iter()
        .filter(|(k, t)| have.get(*k).is_some_and(|h| h.shape == t.shape))
        .map(|(k, t)| (k.clone(), t.clone()))
        .collect();
    if let (Net::MfCnn(_), Some(mine), Some(cnn), Some(bias)) = (
        &net,
        have.get("fc1.weight"),
        w.get("fc1.weight"),
        w.get("fc1.bias"),
    ) {
        if let Some(fused) = last_frame_fusion(&mine.shape, cnn) {
            usable.insert("fc1.weight".into(), fused);
            if have.get("fc1.bias").is_some_and(|h| h.shape == bias.shape) {
                usable.insert("fc1.bias".into(), bias.clone());
            }
        }
    }
    if usable.is_empty() {
        return Err(Error::Config(format!(
            "{}: no tensor fits this network",
            file.display()
        )));
    }
    // Fill the rest with the network's own values so that the check passes.
    let mut all = have;
    let n = usable.len();
    all.extend(usable);
    Ok((checkpoint::load_weights(net, &all, file)?, n))
}

/// The MF-CNN's fusion weights `[out, T * c, 1, 1]` (`shape`) that read only the last of `T`
/// frames through a CNN's first 1x1 layer `[out, c, 1, 1]`; `None` when the shapes do not
/// fit that way.
fn last_frame_fusion(shape: &[usize], cnn: &Named) -> Option<Named> {
    let (&[out, tc, 1, 1], &[o, c, 1, 1]) = (shape, cnn.shape.as_slice()) else {
        return None;
    };
    if o != out || c == 0 || tc % c != 0 || tc == c {
        return None;
    }
    let mut values = vec![0.0f32; out * tc];
    for r in 0..out {
        values[r * tc + tc - c..(r + 1) * tc].copy_from_slice(&cnn.values[r * c..(r + 1) * c]);
    }
    Some(Named {
        shape: shape.to_vec(),
        values,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::checkpoint::init_locked;
    use crate::model::{ModelKind, NetConfig};
    use burn::tensor::{s, Device, Tensor};

    /// A seeded network of `kind` (3 channels, 5 layers, `window` frames).
    pub(crate) fn net(kind: ModelKind, window: usize, device: &Device, seed: u64) -> Net {
        let cfg = NetConfig {
            kind,
            channels: 3,
            layers: 5,
            window,
        };
        init_locked(&cfg, device, Some(seed))
    }

    fn values(t: Tensor<4>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn an_mf_cnn_started_from_a_cnn_is_that_cnn_on_its_last_frame() {
        let dev = Device::flex();
        let Net::Cnn(cnn) = net(ModelKind::Cnn, 1, &dev, 1) else {
            unreachable!()
        };
        let w = checkpoint::weights_of(&Net::Cnn(cnn.clone()));
        let (mf, n) = init_from(net(ModelKind::MfCnn, 3, &dev, 2), &w, Path::new("cnn")).unwrap();
        // The trunk, both 1x1 layers (the first as the last frame's slice) and the deconv.
        assert_eq!(n, w.len());
        let Net::MfCnn(mf) = mf else { unreachable!() };
        let x = Tensor::<5>::random([2, 3, 3, 24, 32], burn::tensor::Distribution::Default, &dev);
        let last = x
            .clone()
            .slice(s![.., 2..3, .., .., ..])
            .reshape([2, 3, 24, 32]);
        let (a, b) = (values(mf.forward(x)), values(cnn.forward(last)));
        let worst = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f32::max);
        assert!(worst < 1e-5, "MF-CNN differs from its CNN by {worst}");
        // The earlier frames' weights are zero, not left at random.
        let fused = &checkpoint::weights_of(&Net::MfCnn(mf))["fc1.weight"];
        assert_eq!(fused.shape, [64, 96, 1, 1]);
        assert!(fused.values[..64].iter().all(|&v| v == 0.0));
    }
}
