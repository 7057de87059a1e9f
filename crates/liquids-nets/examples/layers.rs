use burn::tensor::{Device, Distribution, Tensor};
use liquids_nets::model::pool_relu;
use liquids_nets::{Net, NetConfig};
use std::time::Instant;
fn t<F: FnMut() -> Tensor<4>>(name: &str, mut f: F) {
    let mut v = vec![];
    for _ in 0..4 {
        let s = Instant::now();
        let y = f();
        let _ = y
            .slice(burn::tensor::s![0..1, 0..1, 0..1, 0..1])
            .into_scalar::<f32>();
        v.push(s.elapsed().as_secs_f64() * 1e3);
    }
    v.sort_by(|a, b| a.total_cmp(b));
    println!("{name}: {:.1} ms", v[1]);
}
fn main() {
    let dev = Device::flex();
    let Net::Cnn(m) = NetConfig::default().init(&dev) else {
        panic!()
    };
    let x = Tensor::<4>::random([1, 3, 300, 400], Distribution::Default, &dev);
    let c = &m.trunk.convs;
    t("conv1 3->32 5x5 300x400", || c[0].forward(x.clone()));
    let a = pool_relu(c[0].forward(x.clone()), 5, 2);
    t("pool1 5 s2", || pool_relu(c[0].forward(x.clone()), 5, 2));
    t("conv2 5x5 150x200", || c[1].forward(a.clone()));
    let b = pool_relu(c[1].forward(a.clone()), 5, 2);
    t("conv3 5x5 75x100", || c[2].forward(b.clone()));
    t("pool 5 s1 75x100", || pool_relu(b.clone(), 5, 1));
    t("conv5 17x17 75x100", || c[4].forward(b.clone()));
    t("pool 17 s1 75x100", || pool_relu(b.clone(), 17, 1));
    let h = Tensor::<4>::random([1, 64, 75, 100], Distribution::Default, &dev);
    t("fc1 1x1", || m.fc1.forward(b.clone()));
    t("deconv 64->2 16x16 s4", || {
        m.up.forward(h.clone(), 300, 400)
    });
    t("whole", || m.forward(x.clone()));
}
