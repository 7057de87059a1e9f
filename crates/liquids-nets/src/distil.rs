//! The LSTM-CNN's start fitted to the CNN it starts from (`--lstm-start distil`).
//!
//! An LSTM-CNN started from a CNN (`--init`) takes the CNN's trunk and deconvolution by name,
//! but the CNN's two 64-channel 1x1 layers have no place in it: its convolutional LSTM has 20
//! units per gate, and the layer after it reads 20 channels. Drawn at random, those layers
//! start the network far below its CNN, and its training must find the CNN's function again
//! before it can add anything to it (the MF-CNN, which can start exactly as its CNN, gained
//! 0.647 -> 0.728 best F1 from doing so; BENCHMARKS.md). The CNN's layer cannot be copied: 20
//! of its 64 channels, kept as they are, lose 0.05-0.17 of its best F1, whichever 20.
//!
//! So the LSTM's layers are fitted instead, and the LSTM-CNN starts as a 20-unit
//! approximation of its CNN, its recurrent paths closed:
//! - the input, output and forget gates start constant (weights 0; biases `+B`, `+B`, `-B`,
//!   [`GATE_BIAS`]), so the cell holds `sigmoid(B) tanh(g)` of the frame and keeps only
//!   `sigmoid(-B)` (5 %) of the frame before;
//! - the g gate's weights on the trunk features, its bias, and the 1x1 layer after the LSTM
//!   are fitted by Adam so that the 64 channels into the deconvolution match the CNN's, on the
//!   trunk features of training frames. The error is measured as the deconvolution turns it
//!   into the liquid-minus-background logit (the one difference the softmax sees): `e^T Q e`
//!   per feature pixel, `Q = D D^T` with `D` the deconvolution's liquid-minus-background
//!   kernels. Each feature pixel is weighted as the loss weights its liquid: the positive
//!   weight where its 4x4 block of the frame holds liquid, the negative one elsewhere;
//! - the weights on the fed-back output and on the hidden state start at 0, so training
//!   opens them from the CNN's function, not from noise.
//!
//! The fit is deterministic (a seeded pixel order, burn's CPU kernels). On the standard E1
//! CNN it took 45 s and left 0.96 % of the CNN's spread (228 % with the layers at random),
//! and the untrained LSTM-CNN scored as its CNN (best F1 0.562 against 0.567); trained the
//! preset's 320 iterations from there, the LSTM-CNN scored the same as from the
//! random layers (best F1 0.577 against 0.576; BENCHMARKS.md), its loss rising at the first
//! Adam steps at lr 1e-3, so the presets keep the random start.

use std::time::Instant;

use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::activation::{relu, tanh};
use burn::tensor::{Device, Int, Tensor, TensorData};
use liquids_data::reader::{shuffled, Sample};
use serde::{Deserialize, Serialize};

use crate::checkpoint;
use crate::loss::LossWeights;
use crate::model::{Net, CLASSES, FEATURES, GATE, HIDDEN, RECURRENT};
use crate::weights::{Named, Weights};
use crate::{Error, Result};

/// Training frames the fit reads (spread over the training items).
pub const FRAMES: usize = 384;
/// Adam steps of the fit.
pub const STEPS: usize = 3000;
/// Feature pixels per step.
pub const BATCH: usize = 4096;
/// Peak learning rate of the fit (cosine decay to 0 over [`STEPS`]).
pub const LR: f64 = 1e-2;
/// `B`: the constant gates' bias (input and output `+B`, forget `-B`).
pub const GATE_BIAS: f32 = 3.0;
/// The side of the frame block one trunk feature pixel stands for (the trunk's stride).
const STRIDE: usize = 4;

/// What the fit did, written to `RUN_DIR/start.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DistilReport {
    /// Training frames read.
    pub frames: usize,
    /// Feature pixels fitted (one 32-vector of trunk features each).
    pub pixels: usize,
    /// Adam steps.
    pub steps: usize,
    /// The weighted logit-difference error of the LSTM's path as a fraction of the CNN's
    /// weighted variance around its mean (0: the CNN exactly; 1: no better than the mean),
    /// with the layers as drawn at random, before the fit.
    pub residual_random: f64,
    /// The same fraction with the fitted layers.
    pub residual: f64,
    /// Seconds the fit took, frames' trunk features included.
    pub seconds: f64,
}

/// The fitted layers in a normalised form (features standardised, the output in units of
/// the teacher's spread around its mean), so that Adam's steps suit every scale of CNN; the
/// form folds back into the LSTM's weights exactly ([`Fit::export`]).
#[derive(Module, Debug)]
struct Head {
    /// `[32, 20]`: the g gate's weights on the standardised features.
    g: Param<Tensor<2>>,
    /// `[20]`: the g gate's bias.
    g_bias: Param<Tensor<1>>,
    /// `[20, 64]`: the layer after the LSTM, into output units.
    fc2: Param<Tensor<2>>,
    /// `[64]`: its bias, in output units.
    fc2_bias: Param<Tensor<1>>,
}

/// The fixed scales of [`Head`]: per-feature mean and inverse spread, per-output-channel
/// mean and spread (pixel-weighted).
struct Scales {
    x_mean: Vec<f32>,
    x_inv: Vec<f32>,
    z_mean: Vec<f32>,
    z_std: Vec<f32>,
}

/// [`Scales`] as `[1, C]` tensors on one device.
struct Norm {
    x_mean: Tensor<2>,
    x_inv: Tensor<2>,
    z_mean: Tensor<2>,
    z_std: Tensor<2>,
}

impl Scales {
    fn of(x: &[f32], z: &[f32], w: &[f32]) -> Scales {
        let stats = |v: &[f32], c: usize| {
            let wsum: f64 = w.iter().map(|&a| a as f64).sum();
            let (mut m, mut s) = (vec![0.0f64; c], vec![0.0f64; c]);
            for (row, &wi) in v.chunks(c).zip(w) {
                for (k, &a) in row.iter().enumerate() {
                    m[k] += wi as f64 * a as f64 / wsum;
                }
            }
            for (row, &wi) in v.chunks(c).zip(w) {
                for (k, &a) in row.iter().enumerate() {
                    s[k] += wi as f64 * (a as f64 - m[k]).powi(2) / wsum;
                }
            }
            let sd: Vec<f32> = s.iter().map(|v| v.sqrt().max(1e-3) as f32).collect();
            (m.iter().map(|&v| v as f32).collect::<Vec<f32>>(), sd)
        };
        let (x_mean, x_sd) = stats(x, FEATURES);
        let (z_mean, z_std) = stats(z, HIDDEN);
        Scales {
            x_mean,
            x_inv: x_sd.iter().map(|s| 1.0 / s).collect(),
            z_mean,
            z_std,
        }
    }

    fn on(&self, device: &Device) -> Norm {
        let row = |v: &Vec<f32>| matrix(v.clone(), 1, v.len(), device);
        Norm {
            x_mean: row(&self.x_mean),
            x_inv: row(&self.x_inv),
            z_mean: row(&self.z_mean),
            z_std: row(&self.z_std),
        }
    }
}

/// `sigmoid(GATE_BIAS)`: the constant input and output gates.
fn open_gate() -> f32 {
    1.0 / (1.0 + (-GATE_BIAS).exp())
}

impl Head {
    /// The 64 channels into the deconvolution, the constant gates open.
    ///
    /// # Shapes
    /// `[P, 32]` -> `[P, 64]`
    fn forward(&self, x: Tensor<2>, n: &Norm) -> Tensor<2> {
        let s = open_gate();
        let xn = (x - n.x_mean.clone()) * n.x_inv.clone();
        let g = tanh(xn.matmul(self.g.val()) + self.g_bias.val().unsqueeze::<2>());
        let u = (tanh(g * s) * s).matmul(self.fc2.val()) + self.fc2_bias.val().unsqueeze::<2>();
        relu(u * n.z_std.clone() + n.z_mean.clone())
    }
}

/// The LSTM's path from trunk features to the deconvolution at its first step (state zero):
/// `relu(F sigmoid(B) tanh(sigmoid(B) tanh(A x + a)) + f)`, in `[in, out]` matrices.
#[derive(Clone)]
struct Path {
    /// `[32, 20]`.
    a: Vec<f32>,
    /// `[20]`.
    a_bias: Vec<f32>,
    /// `[20, 64]`.
    f: Vec<f32>,
    /// `[64]`.
    f_bias: Vec<f32>,
}

impl Path {
    /// # Shapes
    /// `[P, 32]` -> `[P, 64]`
    fn forward(&self, x: Tensor<2>, device: &Device) -> Tensor<2> {
        let s = open_gate();
        let g = tanh(
            x.matmul(matrix(self.a.clone(), FEATURES, GATE, device))
                + matrix(self.a_bias.clone(), 1, GATE, device),
        );
        relu(
            (tanh(g * s) * s).matmul(matrix(self.f.clone(), GATE, HIDDEN, device))
                + matrix(self.f_bias.clone(), 1, HIDDEN, device),
        )
    }

    /// The path of an LSTM-CNN's weights.
    fn of(w: &Weights) -> Result<Path> {
        let inputs = FEATURES + RECURRENT + GATE;
        let gates = named(w, "gates.weight", &[4 * GATE, inputs, 1, 1])?;
        let gates_b = named(w, "gates.bias", &[4 * GATE])?;
        let fc2 = named(w, "fc2.weight", &[HIDDEN, GATE, 1, 1])?;
        Ok(Path {
            a: transposed(gates, 3 * GATE, GATE, 0, FEATURES),
            a_bias: gates_b.values[3 * GATE..].to_vec(),
            f: transposed(fc2, 0, HIDDEN, 0, GATE),
            f_bias: named(w, "fc2.bias", &[HIDDEN])?.values.clone(),
        })
    }

    /// `head`'s normalised form folded back: `A = diag(1 / sd_x) A~`, `a = a~ - mean_x A`,
    /// `F = F~ diag(sd_z)`, `f = f~ sd_z + mean_z`.
    fn export(head: &Head, sc: &Scales) -> Result<Path> {
        let g = values(head.g.val())?;
        let gb = values(head.g_bias.val().unsqueeze::<2>())?;
        let f = values(head.fc2.val())?;
        let fb = values(head.fc2_bias.val().unsqueeze::<2>())?;
        let mut a = vec![0.0; FEATURES * GATE];
        let mut a_bias = gb;
        for c in 0..FEATURES {
            for r in 0..GATE {
                let v = g[c * GATE + r] * sc.x_inv[c];
                a[c * GATE + r] = v;
                a_bias[r] -= sc.x_mean[c] * v;
            }
        }
        let mut fw = vec![0.0; GATE * HIDDEN];
        for r in 0..GATE {
            for j in 0..HIDDEN {
                fw[r * HIDDEN + j] = f[r * HIDDEN + j] * sc.z_std[j];
            }
        }
        let f_bias = (0..HIDDEN)
            .map(|j| fb[j] * sc.z_std[j] + sc.z_mean[j])
            .collect();
        Ok(Path {
            a,
            a_bias,
            f: fw,
            f_bias,
        })
    }

    /// Into an LSTM-CNN's weights: the constant gates, the g gate on the features, the
    /// recurrent inputs at 0, and the layer after the LSTM.
    fn install(&self, w: &mut Weights) {
        let inputs = FEATURES + RECURRENT + GATE;
        let mut gw = vec![0.0f32; 4 * GATE * inputs];
        for r in 0..GATE {
            for c in 0..FEATURES {
                gw[(3 * GATE + r) * inputs + c] = self.a[c * GATE + r];
            }
        }
        let mut gb = vec![GATE_BIAS; GATE];
        gb.extend(vec![-GATE_BIAS; GATE]);
        gb.extend(vec![GATE_BIAS; GATE]);
        gb.extend(&self.a_bias);
        let mut fw = vec![0.0f32; HIDDEN * GATE];
        for r in 0..HIDDEN {
            for c in 0..GATE {
                fw[r * GATE + c] = self.f[c * HIDDEN + r];
            }
        }
        for (name, shape, v) in [
            ("gates.weight", vec![4 * GATE, inputs, 1, 1], gw),
            ("gates.bias", vec![4 * GATE], gb),
            ("fc2.weight", vec![HIDDEN, GATE, 1, 1], fw),
            ("fc2.bias", vec![HIDDEN], self.f_bias.clone()),
        ] {
            w.insert(name.into(), Named { shape, values: v });
        }
    }
}

fn named<'a>(w: &'a Weights, name: &str, shape: &[usize]) -> Result<&'a Named> {
    w.get(name).filter(|t| t.shape == shape).ok_or_else(|| {
        Error::Config(format!(
            "--lstm-start distil fits an LSTM-CNN to a CNN: {name} {shape:?} is missing"
        ))
    })
}

fn values(t: Tensor<2>) -> Result<Vec<f32>> {
    t.into_data()
        .try_into_vec::<f32>()
        .map_err(|e| Error::Config(format!("distil: {e:?}")))
}

fn matrix(v: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, [rows, cols]), device)
}

/// Rows `r0..r0 + out`, columns `c0..c0 + inp` of an `[out, in, 1, 1]` 1x1 convolution's
/// weights, transposed to `[inp, out]`.
fn transposed(t: &Named, r0: usize, out: usize, c0: usize, inp: usize) -> Vec<f32> {
    let cols = t.shape[1];
    let mut v = vec![0.0; inp * out];
    for r in 0..out {
        for c in 0..inp {
            v[c * out + r] = t.values[(r0 + r) * cols + c0 + c];
        }
    }
    v
}

/// The trunk features of `frames` as `[P, 32]` rows (frame, row, column order) and each
/// pixel's weight.
fn features(
    net: &Net,
    frames: &[Sample],
    loss: LossWeights,
    device: &Device,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let Net::Lstm(m) = net.valid() else {
        return Err(Error::Config(
            "--lstm-start distil is for the LSTM-CNN".into(),
        ));
    };
    let (mut x, mut w) = (Vec::new(), Vec::new());
    for chunk in frames.chunks(8) {
        let refs: Vec<&Sample> = chunk.iter().collect();
        let f = m
            .trunk
            .forward(crate::training::batch::stack_input(&refs, device));
        let [n, c, fh, fw] = f.dims();
        x.extend(values(f.permute([0, 2, 3, 1]).reshape([n * fh * fw, c]))?);
        for s in chunk {
            let (h, wd) = (s.height as usize, s.width as usize);
            for fy in 0..fh {
                for fx in 0..fw {
                    let liquid = (fy * STRIDE..((fy + 1) * STRIDE).min(h)).any(|y| {
                        (fx * STRIDE..((fx + 1) * STRIDE).min(wd))
                            .any(|xx| s.target[y * wd + xx] == 1)
                    });
                    w.push(if liquid { loss.positive } else { loss.negative });
                }
            }
        }
    }
    Ok((x, w))
}

/// The weighted mean of `e^T Q e` over pixels, `e = got - want` (`[P, 64]`).
fn weighted_error(got: Tensor<2>, want: Tensor<2>, w: Tensor<2>, q: Tensor<2>) -> Tensor<1> {
    let e = got - want;
    ((e.clone().matmul(q) * e).sum_dim(1) * w.clone()).sum() / w.sum()
}

/// `net` (an LSTM-CNN with a CNN's trunk and deconvolution already loaded) with its LSTM and
/// the layer after it fitted to the CNN of `cnn` on `frames` (training frames), as the module
/// doc says. `device` is the one `net` lives on (autodiff); `seed` orders the pixels.
pub fn lstm_from_cnn(
    net: Net,
    cnn: &Weights,
    frames: &[Sample],
    loss: LossWeights,
    seed: u64,
    device: &Device,
) -> Result<(Net, DistilReport)> {
    let started = Instant::now();
    let plain = device.clone().without_autodiff();
    let fc1 = named(cnn, "fc1.weight", &[HIDDEN, FEATURES, 1, 1])?;
    let fc1b = named(cnn, "fc1.bias", &[HIDDEN])?;
    let fc2 = named(cnn, "fc2.weight", &[HIDDEN, HIDDEN, 1, 1])?;
    let fc2b = named(cnn, "fc2.bias", &[HIDDEN])?;
    let mut mine = checkpoint::weights_of(&net);
    let random = Path::of(&mine)?;
    let up = named(&mine, "up.deconv.weight", &[HIDDEN, CLASSES, 16, 16])?;
    if frames.is_empty() {
        return Err(Error::Config(
            "--lstm-start distil: no training frames".into(),
        ));
    }

    // Q = D D^T, D the deconvolution's liquid-minus-background kernels [64, 256].
    let k = 16 * 16;
    let d: Vec<f64> = (0..HIDDEN)
        .flat_map(|c| {
            let base = c * CLASSES * k;
            (0..k).map(move |i| (up.values[base + k + i] - up.values[base + i]) as f64)
        })
        .collect();
    let mut qv = vec![0.0f32; HIDDEN * HIDDEN];
    for a in 0..HIDDEN {
        for b in 0..HIDDEN {
            qv[a * HIDDEN + b] = (0..k).map(|i| d[a * k + i] * d[b * k + i]).sum::<f64>() as f32;
        }
    }

    // The teacher: the CNN's 64 channels into the deconvolution.
    let (xv, wv) = features(&net, frames, loss, &plain)?;
    let p = wv.len();
    let x = matrix(xv.clone(), p, FEATURES, &plain);
    let h1 = relu(
        x.clone().matmul(matrix(
            transposed(fc1, 0, HIDDEN, 0, FEATURES),
            FEATURES,
            HIDDEN,
            &plain,
        )) + matrix(fc1b.values.clone(), 1, HIDDEN, &plain),
    );
    let z = relu(
        h1.matmul(matrix(
            transposed(fc2, 0, HIDDEN, 0, HIDDEN),
            HIDDEN,
            HIDDEN,
            &plain,
        )) + matrix(fc2b.values.clone(), 1, HIDDEN, &plain),
    );
    let zv = values(z.clone())?;
    let (w, q) = (
        matrix(wv.clone(), p, 1, &plain),
        matrix(qv.clone(), HIDDEN, HIDDEN, &plain),
    );
    let score = |path: &Path, unit: f64| -> Result<f64> {
        let e = weighted_error(
            path.forward(x.clone(), &plain),
            z.clone(),
            w.clone(),
            q.clone(),
        );
        Ok(e.into_scalar::<f32>() as f64 / unit)
    };
    // The unit: the teacher's weighted spread around its mean, in the same metric.
    let sc = Scales::of(&xv, &zv, &wv);
    let mean = Path {
        a: vec![0.0; FEATURES * GATE],
        a_bias: vec![0.0; GATE],
        f: vec![0.0; GATE * HIDDEN],
        f_bias: sc.z_mean.clone(),
    };
    let unit = score(&mean, 1.0)?.max(f64::MIN_POSITIVE);
    let residual_random = score(&random, unit)?;

    // The fit, from the LSTM's own seeded draws, standardised.
    let mut head = Head {
        g: Param::from_tensor(matrix(random.a.clone(), FEATURES, GATE, device)),
        g_bias: Param::from_tensor(Tensor::zeros([GATE], device)),
        fc2: Param::from_tensor(matrix(random.f.clone(), GATE, HIDDEN, device)),
        fc2_bias: Param::from_tensor(Tensor::zeros([HIDDEN], device)),
    };
    let norm = sc.on(device);
    let (xa, za, wa, qa) = (
        matrix(xv, p, FEATURES, device),
        matrix(zv, p, HIDDEN, device),
        matrix(wv, p, 1, device),
        matrix(qv, HIDDEN, HIDDEN, device),
    );
    let mut optim = AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
        .init();
    let batch = BATCH.min(p);
    let (mut order, mut at, mut epoch) = (Vec::new(), p, 0u64);
    for step in 0..STEPS {
        if at + batch > p {
            order = shuffled(p, liquids_data::plan::derive_seed(seed, epoch));
            epoch += 1;
            at = 0;
        }
        let idx: Vec<i64> = order[at..at + batch].iter().map(|&i| i as i64).collect();
        at += batch;
        let idx = Tensor::<1, Int>::from_data(TensorData::new(idx, [batch]), device);
        let got = head.forward(xa.clone().select(0, idx.clone()), &norm);
        let l = weighted_error(
            got,
            za.clone().select(0, idx.clone()),
            wa.clone().select(0, idx),
            qa.clone(),
        );
        let grads = GradientsParams::from_grads(l.backward(), &head);
        let lr = LR * 0.5 * (1.0 + (std::f64::consts::PI * step as f64 / STEPS as f64).cos());
        head = optim.step(lr, head, grads);
    }
    let fitted = Path::export(&head.valid(), &sc)?;
    let residual = score(&fitted, unit)?;
    fitted.install(&mut mine);
    let net = checkpoint::load_weights(net, &mine, std::path::Path::new("the fitted LSTM start"))?;
    Ok((
        net,
        DistilReport {
            frames: frames.len(),
            pixels: p,
            steps: STEPS,
            residual_random,
            residual,
            seconds: started.elapsed().as_secs_f64(),
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::init_locked;
    use crate::model::{ModelKind, NetConfig};

    fn config(kind: ModelKind) -> NetConfig {
        NetConfig {
            kind,
            channels: 3,
            layers: 5,
            window: 1,
        }
    }

    /// Frames of a bright disc (the liquid) on a shaded background, the disc's place and size
    /// and the background's shade drawn from `first..first + n`.
    fn frames(first: usize, n: usize, w: u32, h: u32) -> Vec<Sample> {
        let draw = |k: usize, i: u64| {
            (liquids_data::plan::derive_seed(k as u64, i) >> 40) as f32 / (1u64 << 24) as f32
        };
        (first..first + n)
            .map(|k| {
                let (cx, cy) = (draw(k, 0) * w as f32, draw(k, 1) * h as f32);
                let r = 3.0 + 6.0 * draw(k, 2);
                let shade = draw(k, 3);
                let px = (w * h) as usize;
                let mut input = vec![0.0; 3 * px];
                let mut target = vec![0; px];
                for y in 0..h as usize {
                    for x in 0..w as usize {
                        let i = y * w as usize + x;
                        let inside = (x as f32 - cx).hypot(y as f32 - cy) < r;
                        let noise = 0.1 * draw(k, 10 + i as u64);
                        for (c, v) in [0.9, 0.6, 0.3].into_iter().enumerate() {
                            input[c * px + i] = if inside {
                                v + noise
                            } else {
                                shade * (x as f32 / w as f32) * (0.5 + 0.2 * c as f32) + noise
                            };
                        }
                        target[i] = u8::from(inside);
                    }
                }
                Sample {
                    width: w,
                    height: h,
                    channels: 3,
                    input,
                    target,
                }
            })
            .collect()
    }

    fn logit_difference(logits: Tensor<4>) -> Vec<f32> {
        let v = logits.into_data().try_into_vec::<f32>().unwrap();
        let [n, _, h, w] = [v.len() / 2 / (32 * 24), 2, 24, 32];
        (0..n)
            .flat_map(|b| {
                let v = &v;
                (0..h * w).map(move |i| v[(b * 2 + 1) * h * w + i] - v[b * 2 * h * w + i])
            })
            .collect()
    }

    #[test]
    fn a_fitted_lstm_starts_as_its_cnn_with_its_recurrent_paths_closed() {
        let dev = Device::flex();
        let ad = dev.clone().autodiff();
        let cnn = init_locked(&config(ModelKind::Cnn), &dev, Some(1));
        let w = checkpoint::weights_of(&cnn);
        // The trunk and the deconvolution by name, as `--init` loads them.
        let lstm = init_locked(&config(ModelKind::Lstm), &ad, Some(2));
        let mut mine = checkpoint::weights_of(&lstm);
        for (k, t) in &w {
            if mine.get(k).is_some_and(|m| m.shape == t.shape) {
                mine.insert(k.clone(), t.clone());
            }
        }
        let lstm = checkpoint::load_weights(lstm, &mine, std::path::Path::new("t")).unwrap();
        let train = frames(0, 12, 32, 24);
        let (fitted, r) = lstm_from_cnn(lstm, &w, &train, LossWeights::default(), 0, &ad).unwrap();
        assert_eq!((r.frames, r.pixels), (12, 12 * 8 * 6));
        assert!(
            r.residual < 0.1 && r.residual < 0.1 * r.residual_random,
            "residual {} (random {})",
            r.residual,
            r.residual_random
        );

        // On frames it was not fitted on, the first step (state zero, as at test time)
        // gives nearly the CNN's liquid-minus-background logits.
        let test = frames(100, 3, 32, 24);
        let refs: Vec<&Sample> = test.iter().collect();
        let x = crate::training::batch::stack_input(&refs, &dev);
        let (Net::Cnn(c), Net::Lstm(l)) = (cnn, fitted.valid()) else {
            unreachable!()
        };
        let want = logit_difference(c.forward(x.clone()));
        let state = l.zero_state(3, 24, 32, &dev);
        let got = logit_difference(l.step(x, state).0);
        let mean = want.iter().sum::<f32>() / want.len() as f32;
        let spread: f32 = want.iter().map(|v| (v - mean).powi(2)).sum();
        let err: f32 = got.iter().zip(&want).map(|(a, b)| (a - b).powi(2)).sum();
        assert!(err < 0.2 * spread, "error {err} against spread {spread}");

        // The constant gates and the closed recurrent inputs.
        let g = &checkpoint::weights_of(&Net::Lstm(l))["gates.weight"];
        let inputs = FEATURES + RECURRENT + GATE;
        for r in 0..4 * GATE {
            for c in 0..inputs {
                let v = g.values[r * inputs + c];
                if r < 3 * GATE || c >= FEATURES {
                    assert_eq!(v, 0.0, "gate row {r}, input {c}");
                }
            }
        }
    }
}
