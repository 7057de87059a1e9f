//! One optimisation step: the loss of a batch through each network (the LSTM-CNN unrolled in
//! truncated chunks), the frozen or slowed trunk, and Adam.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use liquids_data::reader::Sample;

use super::batch::{stack_input, stack_target, Item};
use super::config::TrainConfig;
use crate::loss::weighted_loss;
use crate::model::Net;
use crate::Result;

/// One iteration on a batch of items; returns the model and the mean loss.
pub(crate) fn step(
    net: Net,
    optim: &mut ModuleOptimizer,
    batch: &[Item],
    cfg: &TrainConfig,
    lr: f64,
    device: &Device,
) -> Result<(Net, f64)> {
    match freeze_if(net, cfg.trunk_lr) {
        Net::Cnn(m) => {
            let frames: Vec<&Sample> = batch.iter().map(|i| &i[0]).collect();
            let loss = weighted_loss(
                m.forward(stack_input(&frames, device)),
                stack_target(&frames, device),
                cfg.loss,
            );
            let l = loss.clone().into_scalar::<f32>() as f64;
            let grads = loss.backward();
            Ok((
                Net::Cnn(update(optim, lr, cfg.trunk_lr, m, |m| &m.trunk, grads)),
                l,
            ))
        }
        Net::MfCnn(m) => {
            let w = batch[0].len();
            let s = &batch[0][0];
            let mut v = Vec::new();
            for item in batch {
                for f in item {
                    v.extend_from_slice(&f.input);
                }
            }
            let x = Tensor::<5>::from_data(
                TensorData::new(
                    v,
                    [
                        batch.len(),
                        w,
                        s.channels,
                        s.height as usize,
                        s.width as usize,
                    ],
                ),
                device,
            );
            let last: Vec<&Sample> = batch.iter().map(|i| &i[w - 1]).collect();
            let loss = weighted_loss(m.forward(x), stack_target(&last, device), cfg.loss);
            let l = loss.clone().into_scalar::<f32>() as f64;
            let grads = loss.backward();
            Ok((
                Net::MfCnn(update(optim, lr, cfg.trunk_lr, m, |m| &m.trunk, grads)),
                l,
            ))
        }
        Net::Lstm(mut m) => {
            let t_len = batch[0].len();
            let s = &batch[0][0];
            let (h, w) = (s.height as usize, s.width as usize);
            // The first step's recurrent output is the ground truth of frame 0 (one-hot).
            let first: Vec<&Sample> = batch.iter().map(|i| &i[0]).collect();
            let mut state = m.zero_state(batch.len(), h, w, device);
            state.y = stack_target(&first, device)
                .one_hot_fill::<4>(2, 1.0, 0.0, 1)
                .float();
            let (mut total, mut chunks) = (0.0, 0);
            let mut t0 = 0;
            while t0 < t_len {
                let t1 = (t0 + cfg.bptt).min(t_len);
                let mut losses = Vec::new();
                for t in t0..t1 {
                    let frames: Vec<&Sample> = batch.iter().map(|i| &i[t]).collect();
                    let (logits, next) = m.step(stack_input(&frames, device), state);
                    losses.push(weighted_loss(
                        logits,
                        stack_target(&frames, device),
                        cfg.loss,
                    ));
                    state = next;
                }
                let loss = Tensor::cat(losses, 0).mean();
                let l = loss.clone().into_scalar::<f32>() as f64;
                let grads = loss.backward();
                m = update(optim, lr, cfg.trunk_lr, m, |m| &m.trunk, grads);
                total += l;
                chunks += 1;
                // Truncate: carry the state's values, not its history.
                state = crate::model::LstmState {
                    h: state.h.detach(),
                    c: state.c.detach(),
                    y: state.y.detach(),
                };
                t0 = t1;
            }
            Ok((Net::Lstm(m), total / chunks as f64))
        }
    }
}

/// `net`, its trunk's parameters off the autodiff graph when `trunk_lr` is 0: no gradient,
/// and no backward pass through the trunk.
pub(crate) fn freeze_if(net: Net, trunk_lr: f64) -> Net {
    if trunk_lr != 0.0 {
        return net;
    }
    match net {
        Net::Cnn(mut m) => {
            m.trunk = m.trunk.no_grad();
            Net::Cnn(m)
        }
        Net::MfCnn(mut m) => {
            m.trunk = m.trunk.no_grad();
            Net::MfCnn(m)
        }
        Net::Lstm(mut m) => {
            m.trunk = m.trunk.no_grad();
            Net::Lstm(m)
        }
    }
}

/// One Adam step of `m` from `grads`: the trunk's parameters (`trunk(&m)`) at
/// `lr * trunk_lr`, the others at `lr`. With `trunk_lr` 1 it is one step over every
/// parameter, as before the option existed (the same bytes).
pub(crate) fn update<M: burn::module::Module>(
    optim: &mut ModuleOptimizer,
    lr: f64,
    trunk_lr: f64,
    m: M,
    trunk: impl Fn(&M) -> &crate::model::Trunk,
    mut grads: burn::tensor::Gradients,
) -> M {
    if trunk_lr == 1.0 {
        let all = GradientsParams::from_grads(grads, &m);
        return optim.step(lr, m, all);
    }
    let of_trunk = GradientsParams::from_module(&mut grads, trunk(&m));
    let rest = GradientsParams::from_grads(grads, &m);
    let m = if of_trunk.is_empty() {
        m
    } else {
        optim.step(lr * trunk_lr, m, of_trunk)
    };
    optim.step(lr, m, rest)
}

/// Adam with PyTorch's defaults (betas 0.9, 0.999; epsilon 1e-8).
pub(crate) fn adam() -> ModuleOptimizer {
    AdamConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
        .init()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint;
    use crate::model::ModelKind;
    use crate::training::init::tests::net;

    #[test]
    fn a_trunk_at_a_fraction_of_the_rate_moves_by_that_fraction_and_at_zero_stays() {
        let dev = Device::flex().autodiff();
        let x = Tensor::<4>::random([1, 3, 24, 32], burn::tensor::Distribution::Default, &dev);
        let lr = 1e-3;
        for trunk_lr in [1.0, 0.1, 0.0] {
            let start = freeze_if(net(ModelKind::Cnn, 1, &dev, 3), trunk_lr);
            let before = checkpoint::weights_of(&start);
            let Net::Cnn(m) = start else { unreachable!() };
            let grads = m.forward(x.clone()).powi_scalar(2).mean().backward();
            let mut optim = adam();
            let after = checkpoint::weights_of(&Net::Cnn(update(
                &mut optim,
                lr,
                trunk_lr,
                m,
                |m| &m.trunk,
                grads,
            )));
            // Adam's first step moves a parameter by about the rate, whatever its gradient.
            let moved = |name: &str| {
                let (a, b) = (&before[name].values, &after[name].values);
                a.iter()
                    .zip(b)
                    .map(|(p, q)| (p - q).abs() as f64)
                    .fold(0.0, f64::max)
            };
            let (trunk, head) = (moved("trunk.convs.0.weight"), moved("fc1.weight"));
            assert!((head / lr - 1.0).abs() < 0.01, "head moved {head}");
            assert!(
                (trunk / lr - trunk_lr).abs() < 0.01,
                "trunk at {trunk_lr}: moved {trunk}"
            );
        }
    }
}
