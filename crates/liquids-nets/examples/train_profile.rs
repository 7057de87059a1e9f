//! Where a CNN train step's time goes: forward with autodiff, backward, optimizer.
//! `cargo run --release -p liquids-nets --example train_profile`
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Int, Tensor};
use liquids_nets::loss::{weighted_loss, LossWeights};
use liquids_nets::{Net, NetConfig};

fn main() {
    let dev = Device::flex().autodiff();
    let Net::Cnn(mut m) = NetConfig::default().init(&dev) else {
        panic!("a CNN")
    };
    let mut opt = AdamConfig::new().with_epsilon(1e-8).init();
    let x = Tensor::<4>::random([4, 3, 152, 200], Distribution::Default, &dev);
    let t = Tensor::<3, Int>::random([4, 152, 200], Distribution::Uniform(0.0, 2.0), &dev);
    // The upsampling deconvolution and the 17x17 convolution alone, forward + backward.
    let h = Tensor::<4>::random([4, 64, 38, 50], Distribution::Default, &dev).require_grad();
    let cin = m.trunk.convs[4].weight.val().dims()[1];
    let h5 = Tensor::<4>::random([4, cin, 38, 50], Distribution::Default, &dev).require_grad();
    for _ in 0..3 {
        let t0 = Instant::now();
        let y = m.up.forward(h.clone(), 152, 200);
        let _ = y.clone().sum().backward();
        let t1 = Instant::now();
        let y = m.trunk.convs[4].forward(h5.clone());
        let _ = y.sum().backward();
        let t2 = Instant::now();
        let c = &m.trunk.convs[4];
        let y = liquids_nets::fourier_conv::conv2d_same(
            h5.clone(),
            c.weight.val(),
            c.bias.as_ref().map(|b| b.val()),
        );
        let _ = y.sum().backward();
        let t3 = Instant::now();
        println!(
            "deconv fwd+bwd {:.0} ms, 17x17 conv fwd+bwd {:.0} ms (library), {:.0} ms (Fourier)",
            (t1 - t0).as_secs_f64() * 1e3,
            (t2 - t1).as_secs_f64() * 1e3,
            (t3 - t2).as_secs_f64() * 1e3
        );
    }
    for i in 0..4 {
        let t0 = Instant::now();
        let logits = m.forward(x.clone());
        let loss = weighted_loss(logits, t.clone(), LossWeights::default());
        let _ = loss.clone().into_scalar::<f32>();
        let t1 = Instant::now();
        let grads = loss.backward();
        let t2 = Instant::now();
        let g = GradientsParams::from_grads(grads, &m);
        m = opt.step(1e-4, m.clone(), g);
        let _ = m.fc1.weight.val().sum().into_scalar::<f32>();
        let t3 = Instant::now();
        if i > 0 {
            println!(
                "forward {:.0} ms, backward {:.0} ms, optimizer {:.0} ms",
                (t1 - t0).as_secs_f64() * 1e3,
                (t2 - t1).as_secs_f64() * 1e3,
                (t3 - t2).as_secs_f64() * 1e3
            );
        }
    }
}
