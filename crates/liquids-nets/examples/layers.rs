//! Each convolution and pool of the networks, the library's against ours, on the CPU:
//! forward without a gradient (inference) and forward + backward (training), median ms.
//! `cargo run --release -p liquids-nets --example layers`
use burn::tensor::module::{conv2d, max_pool2d};
use burn::tensor::ops::{ConvOptions, MaxPoolOptions};
use burn::tensor::{activation::relu, Device, Distribution, Tensor};
use liquids_nets::model::pool_relu;
use std::time::Instant;

fn median(mut f: impl FnMut()) -> f64 {
    f();
    let mut v: Vec<f64> = (0..5)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[2]
}

/// `f` on `x`, then (training) the backward pass of the sum of its output.
fn run(train: bool, f: &dyn Fn(Tensor<4>) -> Tensor<4>, x: &Tensor<4>) {
    let y = f(x.clone());
    if train {
        let _ = y.sum().backward();
    } else {
        let _ = y.sum().into_scalar::<f32>();
    }
}

fn main() {
    liquids_nets::cpu::flush_denormals_everywhere();
    liquids_nets::cpu::keep_freed_memory();
    println!("layer | shape | library ms | ours ms (forward; forward + backward when training)");
    // (what, batch, in channels, out channels, kernel, height, width, training)
    let convs = [
        ("conv1", 1, 3, 32, 5, 300, 400, false),
        ("conv2", 1, 32, 32, 5, 150, 200, false),
        ("conv5 17x17", 1, 32, 32, 17, 75, 100, false),
        ("conv1", 4, 3, 32, 5, 152, 200, true),
        ("conv2", 4, 32, 32, 5, 76, 100, true),
        ("conv3", 4, 32, 32, 5, 38, 50, true),
        ("conv5 17x17", 4, 32, 32, 17, 38, 50, true),
        ("LSTM feedback 1", 1, 2, 20, 5, 152, 200, true),
        ("LSTM feedback 2", 1, 20, 20, 5, 76, 100, true),
    ];
    for (what, n, c, o, k, h, w, train) in convs {
        let dev = if train {
            Device::flex().autodiff()
        } else {
            Device::flex()
        };
        let x = Tensor::<4>::random([n, c, h, w], Distribution::Default, &dev);
        // The first layer's input (an image) needs no gradient.
        let x = if train && c > 3 { x.require_grad() } else { x };
        let wt = Tensor::<4>::random([o, c, k, k], Distribution::Default, &dev);
        let b = Tensor::<1>::random([o], Distribution::Default, &dev);
        let (wt, b) = if train {
            (wt.require_grad(), b.require_grad())
        } else {
            (wt, b)
        };
        let lib = |x: Tensor<4>| {
            let opt = ConvOptions::new([1, 1], [k / 2, k / 2], [1, 1], 1);
            conv2d(x, wt.clone(), Some(b.clone()), opt)
        };
        let ours = |x: Tensor<4>| {
            if k >= 9 {
                liquids_nets::fourier_conv::conv2d_same(x, wt.clone(), Some(b.clone()))
            } else {
                liquids_nets::im2col::conv2d_same(x, wt.clone(), b.clone())
            }
        };
        let (a, z) = (
            median(|| run(train, &lib, &x)),
            median(|| run(train, &ours, &x)),
        );
        println!("{what} | {n}x{c}->{o} {k}x{k} {h}x{w} | {a:.1} | {z:.1}");
    }
    for (what, n, c, k, s, h, w) in [
        ("pool1", 4, 32, 5, 2, 152, 200),
        ("pool5 17", 4, 32, 17, 1, 38, 50),
        ("LSTM feedback pool 1", 1, 20, 5, 2, 152, 200),
    ] {
        let dev = Device::flex().autodiff();
        let x = Tensor::<4>::random([n, c, h, w], Distribution::Default, &dev).require_grad();
        let lib = |x: Tensor<4>| {
            let opt = MaxPoolOptions::new([k, k])
                .with_stride([s, s])
                .with_padding([k / 2, k / 2]);
            relu(max_pool2d(x, opt))
        };
        let ours = |x: Tensor<4>| pool_relu(x, k, s);
        let (a, z) = (
            median(|| run(true, &lib, &x)),
            median(|| run(true, &ours, &x)),
        );
        println!("{what} + ReLU | {n}x{c} {k}x{k} s{s} {h}x{w} | {a:.1} | {z:.1}");
    }
}
