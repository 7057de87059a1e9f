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

pub use crate::pool::pool_relu;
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
    /// The same network in evaluation mode, its tensors off the autodiff graph.
    pub fn valid(&self) -> Net {
        use burn::module::Module;
        match self {
            Net::Cnn(m) => Net::Cnn(m.valid()),
            Net::MfCnn(m) => Net::MfCnn(m.valid()),
            Net::Lstm(m) => Net::Lstm(m.valid()),
        }
    }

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
