//! The three networks, exactly as `torch_nets.py`: same layers, paddings, pool strides, crop
//! after the deconvolution, LSTM gate order (i, f, o, g) and feedback convolutions. Field
//! names follow the PyTorch modules, so parameter paths (`trunk.convs.0.weight`,
//! `up.deconv.bias`, ...) are the safetensors names of the reference.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::PaddingConfig2d;
use burn::tensor::activation::{relu, sigmoid, softmax, tanh};
use burn::tensor::{s, Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Trunk features per layer.
pub const FEATURES: usize = 32;
/// Channels of each feedback convolution of the LSTM-CNN.
pub const RECURRENT: usize = 20;
/// Units per LSTM gate.
pub const GATE: usize = 20;
/// Width of the 1x1 head layers.
pub const HIDDEN: usize = 64;
/// Output classes: not liquid, liquid.
pub const CLASSES: usize = 2;
/// Trunk kernel sizes.
pub const KERNELS: [usize; 5] = [5, 5, 5, 5, 17];

/// Which network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelKind {
    /// Single-frame CNN.
    Cnn,
    /// Multi-frame CNN over a window of frames.
    MfCnn,
    /// CNN with a convolutional LSTM.
    Lstm,
}

impl ModelKind {
    /// All three.
    pub const ALL: [ModelKind; 3] = [ModelKind::Cnn, ModelKind::MfCnn, ModelKind::Lstm];
}

liquids_scene::cli_names!(ModelKind, "model", { Cnn => "cnn", MfCnn => "mfcnn", Lstm => "lstm" });

/// A network's shape: everything that fixes its parameter tensors.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// Which network.
    pub kind: ModelKind,
    /// Input channels: 3 (RGB) or 4 (segmented one-hot).
    pub channels: usize,
    /// Trunk layers: 5 (detection) or 3 (tracking).
    pub layers: usize,
    /// Frames per MF-CNN window (ignored by the others; 32 in the paper).
    pub window: usize,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            kind: ModelKind::Cnn,
            channels: 3,
            layers: 5,
            window: 32,
        }
    }
}

impl NetConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !(self.channels == 3 || self.channels == 4) {
            return Err(Error::Config(format!(
                "channels = {}: must be 3 (RGB) or 4 (segmented)",
                self.channels
            )));
        }
        if !(1..=5).contains(&self.layers) {
            return Err(Error::Config(format!(
                "layers = {}: must be 1..=5 (the paper uses 5 and 3)",
                self.layers
            )));
        }
        if self.kind == ModelKind::MfCnn && !(1..=256).contains(&self.window) {
            return Err(Error::Config(format!(
                "window = {}: must be 1..=256",
                self.window
            )));
        }
        Ok(())
    }

    /// Smallest input side the network takes: the first two pools halve it, and the
    /// largest trunk kernel must not exceed the padded map.
    pub fn min_side(&self) -> usize {
        8
    }

    /// Builds the network with fresh random weights.
    pub fn init(&self, device: &Device) -> Net {
        match self.kind {
            ModelKind::Cnn => Net::Cnn(Cnn {
                trunk: Trunk::new(self.channels, self.layers, device),
                fc1: conv(FEATURES, HIDDEN, 1, device),
                fc2: conv(HIDDEN, HIDDEN, 1, device),
                up: Upsample::new(device),
            }),
            ModelKind::MfCnn => Net::MfCnn(MfCnn {
                trunk: Trunk::new(self.channels, self.layers, device),
                fc1: conv(FEATURES * self.window, HIDDEN, 1, device),
                fc2: conv(HIDDEN, HIDDEN, 1, device),
                up: Upsample::new(device),
            }),
            ModelKind::Lstm => Net::Lstm(LstmCnn {
                trunk: Trunk::new(self.channels, self.layers, device),
                recur: vec![
                    conv(CLASSES, RECURRENT, 5, device),
                    conv(RECURRENT, RECURRENT, 5, device),
                    conv(RECURRENT, RECURRENT, 5, device),
                ],
                gates: conv(FEATURES + RECURRENT + GATE, 4 * GATE, 1, device),
                fc2: conv(GATE, HIDDEN, 1, device),
                up: Upsample::new(device),
            }),
        }
    }
}

/// A `k x k` convolution with PyTorch's `padding = k // 2`.
fn conv(cin: usize, cout: usize, k: usize, device: &Device) -> Conv2d {
    let p = k / 2;
    Conv2dConfig::new([cin, cout], [k, k])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .init(device)
}

/// Max-pool with kernel `k`, stride `s`, padding `k / 2` (padded with -inf), then ReLU,
/// exactly as PyTorch's `relu(max_pool2d(x, k, s, k // 2))`.
///
/// On the CPU (`flex`) device, inference (a tensor that carries no gradient) takes our direct
/// kernel [`pool_relu_cpu`] (burn flex's pool took 70-85 ms per call at the paper's sizes, ours
/// a few), and training our kernel's argmax positions with `gather` ([`pool_relu_gather`]).
/// Other devices take the library's pool.
pub fn pool_relu(x: Tensor<4>, k: usize, s: usize) -> Tensor<4> {
    if x.device().without_autodiff() == Device::flex() {
        if !x.is_tracked() {
            return pool_relu_cpu(x, k, s);
        }
        return pool_relu_gather(x, k, s);
    }
    library_pool_relu(x, k, s)
}

/// The same pool for training on the CPU: the positions of the maxima found by our kernel
/// ([`pool_argmax`], first position on ties), then the values taken from the input by
/// `gather`, whose backward sends each output's gradient to its maximum.
fn pool_relu_gather(x: Tensor<4>, k: usize, s: usize) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let device = x.device();
    let Ok(v) = x.clone().into_data().try_into_vec::<f32>() else {
        return library_pool_relu(x, k, s);
    };
    let (oh, ow, idx) = pool_argmax(&v, [n, c, h, w], k, s);
    let idx = Tensor::<2, burn::tensor::Int>::from_data(
        burn::tensor::TensorData::new(idx, [n * c, oh * ow]),
        &device,
    );
    relu(
        x.reshape([n * c, h * w])
            .gather(1, idx)
            .reshape([n, c, oh, ow]),
    )
}

/// Windowed (value, position) maxima over `k` padded by `k / 2`, every `s`-th window, of the
/// `n` entries `val(0..n)`: first position on ties. Naive for `k <= 8`, else van Herk /
/// Gil-Werman with positions.
fn window_argmax(
    n: usize,
    k: usize,
    s: usize,
    val: impl Fn(usize) -> f32,
    out: &mut [(f32, u32)],
    scratch: &mut Vec<(f32, u32)>,
) {
    let p = k / 2;
    let count = (n + 2 * p - k) / s + 1;
    let at = |i: isize| {
        if i < 0 || i as usize >= n {
            (f32::NEG_INFINITY, u32::MAX)
        } else {
            (val(i as usize), i as u32)
        }
    };
    if k <= 8 {
        for (o, dst) in out.iter_mut().enumerate().take(count) {
            let a = (o * s) as isize - p as isize;
            let mut m = (f32::NEG_INFINITY, u32::MAX);
            for j in 0..k as isize {
                let e = at(a + j);
                if e.0 > m.0 || m.1 == u32::MAX && e.1 != u32::MAX {
                    m = e;
                }
            }
            *dst = m;
        }
        return;
    }
    let len = n + 2 * p;
    let blocks = len.div_ceil(k) * k;
    scratch.clear();
    scratch.resize(2 * blocks, (f32::NEG_INFINITY, u32::MAX));
    let (g, h) = scratch.split_at_mut(blocks);
    // Later entries replace only when strictly larger (g) / earlier ones win ties (h).
    for i in 0..blocks {
        let e = at(i as isize - p as isize);
        g[i] = if i % k == 0 || e.0 > g[i - 1].0 || g[i - 1].1 == u32::MAX && e.1 != u32::MAX {
            e
        } else {
            g[i - 1]
        };
    }
    for i in (0..blocks).rev() {
        let e = at(i as isize - p as isize);
        h[i] = if i % k == k - 1 || e.0 >= h[i + 1].0 && e.1 != u32::MAX || h[i + 1].1 == u32::MAX {
            e
        } else {
            h[i + 1]
        };
    }
    for (o, dst) in out.iter_mut().enumerate().take(count) {
        let a = o * s;
        let (l, r) = (h[a], g[a + k - 1]);
        *dst = if l.1 != u32::MAX && (l.0 >= r.0 || r.1 == u32::MAX) {
            l
        } else {
            r
        };
    }
}

/// Per plane of the `[n, c, h, w]` values `v`, the flat position (`y * w + x`) of the maximum
/// of every pooling window: `(out height, out width, positions)` (plane-major).
fn pool_argmax(
    v: &[f32],
    [n, c, h, w]: [usize; 4],
    k: usize,
    s: usize,
) -> (usize, usize, Vec<i64>) {
    use rayon::prelude::*;
    let p = k / 2;
    let (oh, ow) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
    let mut idx = vec![0i64; n * c * oh * ow];
    if k <= 8 {
        idx.par_chunks_mut(oh * ow)
            .zip(v.par_chunks(h * w))
            .for_each_init(
                || {
                    (
                        (vec![0f32; w], vec![0u32; w]),
                        (
                            vec![f32::NEG_INFINITY; w + 2 * p],
                            vec![u32::MAX; w + 2 * p],
                        ),
                    )
                },
                |((colv, coly), (pv, py)), (dst, plane)| {
                    small_window_argmax(plane, [h, w], k, s, (colv, coly), (pv, py), dst)
                },
            );
        return (oh, ow, idx);
    }
    idx.par_chunks_mut(oh * ow)
        .zip(v.par_chunks(h * w))
        .for_each_init(
            || {
                (
                    vec![(0f32, 0u32); h * ow],
                    vec![(0f32, 0u32); oh],
                    Vec::new(),
                )
            },
            |(rows, col, scratch), (dst, plane)| {
                for y in 0..h {
                    let row = &plane[y * w..(y + 1) * w];
                    window_argmax(
                        w,
                        k,
                        s,
                        |i| row[i],
                        &mut rows[y * ow..(y + 1) * ow],
                        scratch,
                    );
                }
                for x in 0..ow {
                    window_argmax(h, k, s, |i| rows[i * ow + x].0, col, scratch);
                    for (y, e) in col.iter().enumerate() {
                        let r = e.1 as usize;
                        dst[y * ow + x] = (r * w + rows[r * ow + x].1 as usize) as i64;
                    }
                }
            },
        );
    (oh, ow, idx)
}

/// [`pool_argmax`] of one `[h, w]` plane for windows of `k <= 8`: per output row, the
/// maximum of each column over the window's rows (a pass over whole rows, branch-free so that
/// the compiler vectorises it), then of those over each window's columns. First position in
/// row-major order on ties, as the library and PyTorch: the earlier row wins, then the earlier
/// column. `colv`, `coly` hold `w` entries; `pv`, `py` `w + 2 * (k / 2)` with -inf and
/// `u32::MAX` in the `k / 2` entries at each end.
#[allow(clippy::too_many_arguments)]
fn small_window_argmax(
    plane: &[f32],
    [h, w]: [usize; 2],
    k: usize,
    s: usize,
    (colv, coly): (&mut [f32], &mut [u32]),
    (pv, py): (&mut [f32], &mut [u32]),
    dst: &mut [i64],
) {
    let p = k / 2;
    let ow = (w + 2 * p - k) / s + 1;
    for (oy, out) in dst.chunks_mut(ow).enumerate() {
        let y0 = (oy * s).saturating_sub(p);
        let y1 = (oy * s + k - p).min(h);
        colv.copy_from_slice(&plane[y0 * w..(y0 + 1) * w]);
        coly.fill(y0 as u32);
        for y in y0 + 1..y1 {
            let row = &plane[y * w..(y + 1) * w];
            let yy = y as u32;
            let (colv, coly) = (&mut colv[..w], &mut coly[..w]);
            for x in 0..w {
                let (v, old) = (row[x], colv[x]);
                let m = ((v > old) as u32).wrapping_neg();
                colv[x] = old.max(v);
                coly[x] = (yy & m) | (coly[x] & !m);
            }
        }
        pv[p..p + w].copy_from_slice(colv);
        py[p..p + w].copy_from_slice(coly);
        for (ox, o) in out.iter_mut().enumerate() {
            let a = ox * s;
            let (mut bv, mut by, mut bx) = (pv[a], py[a], a as u32);
            for x in a + 1..a + k {
                let (v, y) = (pv[x], py[x]);
                let m = (((v > bv) | ((v == bv) & (y < by))) as u32).wrapping_neg();
                bv = if m != 0 { v } else { bv };
                by = (y & m) | (by & !m);
                bx = (x as u32 & m) | (bx & !m);
            }
            *o = (by as usize * w + bx as usize - p) as i64;
        }
    }
}

fn library_pool_relu(x: Tensor<4>, k: usize, s: usize) -> Tensor<4> {
    relu(burn::tensor::module::max_pool2d(
        x,
        burn::tensor::ops::MaxPoolOptions::new([k, k])
            .with_stride([s, s])
            .with_padding([k / 2, k / 2]),
    ))
}

/// Windowed maxima of `src` (length `n`, stride `step` between entries) over windows of `k`
/// padded by `k / 2` with -inf, every `s`-th window, into `dst` (stride `dst_step`). Windows
/// of more than 8 use van Herk / Gil-Werman's prefix and suffix maxima (3 comparisons per
/// entry whatever `k`).
#[allow(clippy::too_many_arguments)]
fn window_max(
    src: &[f32],
    n: usize,
    step: usize,
    k: usize,
    s: usize,
    dst: &mut [f32],
    dst_step: usize,
    scratch: &mut Vec<f32>,
) {
    let p = k / 2;
    let count = (n + 2 * p - k) / s + 1;
    let at = |i: isize| {
        if i < 0 || i as usize >= n {
            f32::NEG_INFINITY
        } else {
            src[i as usize * step]
        }
    };
    if k <= 8 {
        for o in 0..count {
            let a = (o * s) as isize - p as isize;
            let mut m = f32::NEG_INFINITY;
            for j in 0..k as isize {
                m = m.max(at(a + j));
            }
            dst[o * dst_step] = m;
        }
        return;
    }
    // Padded sequence of length len = n + 2p, in blocks of k: g = prefix maxima within each
    // block, h = suffix maxima; the window [a, a + k) is max(h[a], g[a + k - 1]).
    let len = n + 2 * p;
    let blocks = len.div_ceil(k) * k;
    scratch.clear();
    scratch.resize(2 * blocks, f32::NEG_INFINITY);
    let (g, h) = scratch.split_at_mut(blocks);
    for i in 0..blocks {
        let v = at(i as isize - p as isize);
        g[i] = if i % k == 0 { v } else { g[i - 1].max(v) };
    }
    for i in (0..blocks).rev() {
        let v = at(i as isize - p as isize);
        h[i] = if i % k == k - 1 || i + 1 == blocks {
            v
        } else {
            h[i + 1].max(v)
        };
    }
    for o in 0..count {
        let a = o * s;
        dst[o * dst_step] = h[a].max(g[a + k - 1]);
    }
}

/// [`pool_relu`] as a direct CPU kernel on the tensor's values (no gradient): per plane, the
/// windowed maxima along the width, then along the height, then the ReLU.
fn pool_relu_cpu(x: Tensor<4>, k: usize, s: usize) -> Tensor<4> {
    use rayon::prelude::*;
    let [n, c, h, w] = x.dims();
    let device = x.device();
    let v: Vec<f32> = match x.clone().into_data().try_into_vec::<f32>() {
        Ok(v) => v,
        // Not f32: the library's pool.
        Err(_) => return library_pool_relu(x, k, s),
    };
    let p = k / 2;
    let (oh, ow) = ((h + 2 * p - k) / s + 1, (w + 2 * p - k) / s + 1);
    let mut out = vec![0f32; n * c * oh * ow];
    out.par_chunks_mut(oh * ow)
        .zip(v.par_chunks(h * w))
        .for_each_init(
            || (vec![0f32; h * ow], Vec::new()),
            |(rows, scratch), (dst, plane)| {
                for y in 0..h {
                    window_max(&plane[y * w..], w, 1, k, s, &mut rows[y * ow..], 1, scratch);
                }
                for x in 0..ow {
                    window_max(&rows[x..], h, ow, k, s, &mut dst[x..], ow, scratch);
                }
                for d in dst.iter_mut() {
                    *d = d.max(0.0);
                }
            },
        );
    Tensor::from_data(burn::tensor::TensorData::new(out, [n, c, oh, ow]), &device)
}

/// conv -> max-pool (same kernel; stride 2 for the first two, else 1) -> ReLU, per layer.
#[derive(Module, Debug)]
pub struct Trunk {
    /// The convolutions.
    pub convs: Vec<Conv2d>,
}

impl Trunk {
    fn new(cin: usize, layers: usize, device: &Device) -> Trunk {
        Trunk {
            convs: (0..layers)
                .map(|i| {
                    conv(
                        if i == 0 { cin } else { FEATURES },
                        FEATURES,
                        KERNELS[i],
                        device,
                    )
                })
                .collect(),
        }
    }

    /// # Shapes
    /// `[N, C, H, W]` -> `[N, 32, ceil(ceil(H/2)/2), ceil(ceil(W/2)/2)]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let mut x = x;
        for (i, c) in self.convs.iter().enumerate() {
            let k = c.kernel_size[0];
            x = pool_relu(convolve(c, x), k, if i < 2 { 2 } else { 1 });
        }
        x
    }
}

/// Kernels from this size up are convolved through the DFT on the CPU.
const FOURIER_FROM: usize = 9;

/// One trunk or feedback convolution (odd square kernel, stride 1, padding `k / 2`). On the
/// CPU (`flex`) large kernels (the 17x17 layer) go through the DFT ([`crate::fourier_conv`]),
/// the others through our im2col kernels ([`crate::im2col`]): the same convolution to float
/// rounding (logits within ~1e-6 relative of the library's), forward and backward faster.
/// Other devices take the library's convolution.
fn convolve(c: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    let k = c.kernel_size[0];
    let ours = k % 2 == 1
        && c.kernel_size[1] == k
        && c.stride == [1, 1]
        && c.dilation == [1, 1]
        && c.groups == 1
        && x.device().without_autodiff() == Device::flex();
    match &c.bias {
        Some(b) if ours && k >= FOURIER_FROM => {
            crate::fourier_conv::conv2d_same(x, c.weight.val(), Some(b.val()))
        }
        Some(b) if ours && k > 1 => crate::im2col::conv2d_same(x, c.weight.val(), b.val()),
        _ => c.forward(x),
    }
}

/// The 16x16, stride-4 deconvolution back to the input size, cropped.
#[derive(Module, Debug)]
pub struct Upsample {
    /// The transposed convolution.
    pub deconv: ConvTranspose2d,
}

impl Upsample {
    fn new(device: &Device) -> Upsample {
        Upsample {
            deconv: ConvTranspose2dConfig::new([HIDDEN, CLASSES], [16, 16])
                .with_stride([4, 4])
                .with_padding([6, 6])
                .init(device),
        }
    }

    /// # Shapes
    /// `[N, 64, h, w]` -> `[N, 2, H, W]` (the first `H x W` of `4h x 4w`)
    pub fn forward(&self, x: Tensor<4>, h: usize, w: usize) -> Tensor<4> {
        self.deconv.forward(x).slice(s![.., .., ..h, ..w])
    }
}

/// The single-frame CNN.
#[derive(Module, Debug)]
pub struct Cnn {
    /// Trunk.
    pub trunk: Trunk,
    /// First 1x1 layer.
    pub fc1: Conv2d,
    /// Second 1x1 layer.
    pub fc2: Conv2d,
    /// Deconvolution.
    pub up: Upsample,
}

impl Cnn {
    /// # Shapes
    /// `[N, C, H, W]` -> logits `[N, 2, H, W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = x.dims();
        let f = relu(
            self.fc2
                .forward(relu(self.fc1.forward(self.trunk.forward(x)))),
        );
        self.up.forward(f, h, w)
    }
}

/// The multi-frame CNN: every frame of the window through the same trunk, features
/// concatenated channel-wise (oldest first), predicting the last frame.
#[derive(Module, Debug)]
pub struct MfCnn {
    /// Trunk shared by the frames.
    pub trunk: Trunk,
    /// First 1x1 layer over the concatenated features.
    pub fc1: Conv2d,
    /// Second 1x1 layer.
    pub fc2: Conv2d,
    /// Deconvolution.
    pub up: Upsample,
}

impl MfCnn {
    /// Frames per window.
    pub fn window(&self) -> usize {
        self.fc1.weight.dims()[1] / FEATURES
    }

    /// # Shapes
    /// `[N, T, C, H, W]` -> logits `[N, 2, H, W]`, `T` the window
    pub fn forward(&self, x: Tensor<5>) -> Tensor<4> {
        let [n, t, c, h, w] = x.dims();
        let f = self.trunk.forward(x.reshape([n * t, c, h, w]));
        let [_, fc, fh, fw] = f.dims();
        self.head(f.reshape([n, t * fc, fh, fw]), h, w)
    }

    /// The head over concatenated trunk features `[N, T*32, h, w]`, for an `H x W` output.
    pub fn head(&self, features: Tensor<4>, h: usize, w: usize) -> Tensor<4> {
        self.up.forward(
            relu(self.fc2.forward(relu(self.fc1.forward(features)))),
            h,
            w,
        )
    }
}

/// The recurrent state of the LSTM-CNN between frames.
#[derive(Clone, Debug)]
pub struct LstmState {
    /// Hidden state `[N, 20, h, w]`.
    pub h: Tensor<4>,
    /// Cell state `[N, 20, h, w]`.
    pub c: Tensor<4>,
    /// The previous softmax output `[N, 2, H, W]`.
    pub y: Tensor<4>,
}

/// The CNN with its first 1x1 layer replaced by a convolutional LSTM (1x1 kernels, 20 per
/// gate, gate order i, f, o, g), fed back its previous softmax output through three convs.
#[derive(Module, Debug)]
pub struct LstmCnn {
    /// Trunk.
    pub trunk: Trunk,
    /// Feedback convolutions (5x5, pools of stride 2, 2, 1).
    pub recur: Vec<Conv2d>,
    /// All four gates as one 1x1 convolution over [features, feedback, hidden].
    pub gates: Conv2d,
    /// The 1x1 layer after the LSTM.
    pub fc2: Conv2d,
    /// Deconvolution.
    pub up: Upsample,
}

impl LstmCnn {
    fn feedback(&self, y: Tensor<4>) -> Tensor<4> {
        let mut y = y;
        for (i, c) in self.recur.iter().enumerate() {
            y = pool_relu(convolve(c, y), 5, if i < 2 { 2 } else { 1 });
        }
        y
    }

    /// The zero state for a batch of `n` frames of `h x w` (trunk maps of `fh x fw`).
    pub fn zero_state(&self, n: usize, h: usize, w: usize, device: &Device) -> LstmState {
        let (fh, fw) = (h.div_ceil(2).div_ceil(2), w.div_ceil(2).div_ceil(2));
        LstmState {
            h: Tensor::zeros([n, GATE, fh, fw], device),
            c: Tensor::zeros([n, GATE, fh, fw], device),
            y: Tensor::zeros([n, CLASSES, h, w], device),
        }
    }

    /// One time step from the trunk features `[N, 32, h, w]` of the frame.
    ///
    /// # Shapes
    /// features `[N, 32, h, w]` -> logits `[N, 2, H, W]`, next state
    pub fn step_features(
        &self,
        features: Tensor<4>,
        state: LstmState,
        h: usize,
        w: usize,
    ) -> (Tensor<4>, LstmState) {
        let z = self.gates.forward(Tensor::cat(
            vec![features, self.feedback(state.y), state.h],
            1,
        ));
        let mut g = z.chunk(4, 1).into_iter();
        let (i, f, o, gg) = match (g.next(), g.next(), g.next(), g.next()) {
            (Some(i), Some(f), Some(o), Some(gg)) => (i, f, o, gg),
            _ => unreachable!("a 4*GATE-channel tensor splits into 4 chunks"),
        };
        let c = sigmoid(f) * state.c + sigmoid(i) * tanh(gg);
        let hs = sigmoid(o) * tanh(c.clone());
        let logits = self.up.forward(relu(self.fc2.forward(hs.clone())), h, w);
        let y = softmax(logits.clone(), 1);
        (logits, LstmState { h: hs, c, y })
    }

    /// One time step on a frame (the streaming API).
    ///
    /// # Shapes
    /// frame `[N, C, H, W]` -> logits `[N, 2, H, W]`, next state
    pub fn step(&self, frame: Tensor<4>, state: LstmState) -> (Tensor<4>, LstmState) {
        let [_, _, h, w] = frame.dims();
        let f = self.trunk.forward(frame);
        self.step_features(f, state, h, w)
    }

    /// The whole sequence; `first` is the recurrent output fed at step 0 (the one-hot ground
    /// truth of frame 0 in training; zeros when `None`, as at test time).
    ///
    /// # Shapes
    /// `[T, N, C, H, W]` -> logits `[T, N, 2, H, W]`
    pub fn forward(&self, x: Tensor<5>, first: Option<Tensor<4>>) -> Tensor<5> {
        let [t, n, c, h, w] = x.dims();
        let device = x.device();
        let feats = self.trunk.forward(x.reshape([t * n, c, h, w]));
        let [_, fc, fh, fw] = feats.dims();
        let feats = feats.reshape([t, n, fc, fh, fw]);
        let mut state = self.zero_state(n, h, w, &device);
        if let Some(y) = first {
            state.y = y;
        }
        let mut out = Vec::with_capacity(t);
        for k in 0..t {
            let f = feats
                .clone()
                .slice(s![k..k + 1, .., .., .., ..])
                .reshape([n, fc, fh, fw]);
            let (logits, next) = self.step_features(f, state, h, w);
            out.push(logits.unsqueeze_dim::<5>(0));
            state = next;
        }
        Tensor::cat(out, 0)
    }
}

/// Any of the three networks.
#[derive(Module, Debug)]
pub enum Net {
    /// Single-frame CNN.
    Cnn(Cnn),
    /// Multi-frame CNN.
    MfCnn(MfCnn),
    /// LSTM-CNN.
    Lstm(LstmCnn),
}

impl Net {
    /// Which network this is.
    pub fn kind(&self) -> ModelKind {
        match self {
            Net::Cnn(_) => ModelKind::Cnn,
            Net::MfCnn(_) => ModelKind::MfCnn,
            Net::Lstm(_) => ModelKind::Lstm,
        }
    }

    /// The trunk.
    pub fn trunk(&self) -> &Trunk {
        match self {
            Net::Cnn(m) => &m.trunk,
            Net::MfCnn(m) => &m.trunk,
            Net::Lstm(m) => &m.trunk,
        }
    }

    /// Its configuration, read off the parameter shapes.
    pub fn config(&self) -> NetConfig {
        let t = self.trunk();
        NetConfig {
            kind: self.kind(),
            channels: t.convs.first().map_or(3, |c| c.weight.dims()[1]),
            layers: t.convs.len(),
            window: match self {
                Net::MfCnn(m) => m.window(),
                _ => NetConfig::default().window,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::module::max_pool2d;
    use burn::tensor::ops::MaxPoolOptions;
    use burn::tensor::Distribution;

    #[test]
    fn the_training_pool_gives_the_library_pools_values_and_gradients() {
        let dev = Device::flex().autodiff();
        for (k, s, h, w) in [
            (5, 2, 21, 30),
            (5, 1, 9, 11),
            (17, 1, 12, 9),
            (17, 1, 30, 40),
            (9, 2, 19, 23),
            (5, 2, 1, 1),
            (5, 2, 20, 30),
            (5, 1, 9, 13),
            (17, 1, 12, 10),
        ] {
            // Every other case on few levels, so that windows hold ties (as flat image regions
            // do): both pools then pick the first maximum in row-major order.
            let x0 = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let x0 = if (h + w) % 2 == 0 { x0.round() } else { x0 };
            let (xa, xb) = (x0.clone().require_grad(), x0.require_grad());
            let ya = pool_relu(xa.clone() * 1.0, k, s);
            let yb = library_pool_relu(xb.clone() * 1.0, k, s);
            let (va, vb) = (
                ya.to_data().try_to_vec::<f32>().unwrap(),
                yb.to_data().try_to_vec::<f32>().unwrap(),
            );
            assert_eq!(va, vb, "values k {k} s {s} {h}x{w}");
            let weights = Tensor::<4>::random(ya.dims(), Distribution::Default, &dev);
            let (ga, gb) = (
                (ya * weights.clone()).sum().backward(),
                (yb * weights).sum().backward(),
            );
            let (da, db) = (
                xa.grad(&ga).unwrap().to_data().try_to_vec::<f32>().unwrap(),
                xb.grad(&gb).unwrap().to_data().try_to_vec::<f32>().unwrap(),
            );
            assert_eq!(da, db, "gradients k {k} s {s} {h}x{w}");
        }
    }

    #[test]
    fn the_pool_passes_gradients_when_training() {
        let dev = Device::flex().autodiff();
        let w =
            Tensor::<4>::random([1, 2, 9, 11], Distribution::Normal(0.0, 1.0), &dev).require_grad();
        let y = pool_relu(w.clone() * 2.0, 5, 2);
        assert!(y.is_tracked());
        let g = y.sum().backward();
        let gw = w.grad(&g).expect("a gradient reaches the pool's input");
        let v = gw.to_data().try_to_vec::<f32>().unwrap();
        // One 2 per maximum that is positive, 0 elsewhere.
        assert!(v.iter().any(|&x| x == 2.0) && v.iter().all(|&x| x == 0.0 || x >= 2.0));
    }

    #[test]
    fn the_direct_pool_equals_the_library_pool() {
        let dev = Device::flex();
        for (k, s, h, w) in [
            (5, 2, 21, 30),
            (5, 1, 9, 11),
            (17, 1, 12, 9),
            (17, 1, 30, 40),
            (5, 2, 4, 5),
            (17, 1, 5, 3),
            (9, 2, 19, 23),
            (5, 2, 1, 1),
        ] {
            let x = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0.0, 1.0), &dev);
            let want = relu(max_pool2d(
                x.clone(),
                MaxPoolOptions::new([k, k])
                    .with_stride([s, s])
                    .with_padding([k / 2, k / 2]),
            ));
            let got = pool_relu(x, k, s);
            assert_eq!(got.dims(), want.dims(), "k {k} s {s} {h}x{w}");
            let (a, b) = (
                got.to_data().try_to_vec::<f32>().unwrap(),
                want.to_data().try_to_vec::<f32>().unwrap(),
            );
            assert_eq!(a, b, "k {k} s {s} {h}x{w}");
        }
    }
}
