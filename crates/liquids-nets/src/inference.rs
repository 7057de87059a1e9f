//! Inference helpers: images to tensors, and streaming networks for live use (the LSTM-CNN
//! one frame at a time with its state; the MF-CNN computing each frame's trunk once and
//! reusing it across sliding windows).

use std::collections::VecDeque;

use burn::tensor::{Device, Tensor, TensorData};

use crate::model::{Cnn, LstmCnn, LstmState, MfCnn, Net, NetConfig};
use crate::{Error, Result};

/// A `[1, C, H, W]` tensor from channel-major values, checking the channel count and size
/// against the network.
pub fn image_tensor(
    cfg: &NetConfig,
    channels: usize,
    h: usize,
    w: usize,
    values: Vec<f32>,
    device: &Device,
) -> Result<Tensor<4>> {
    if channels != cfg.channels {
        return Err(Error::Input(format!(
            "{channels} channels, the {} network takes {}",
            cfg.kind, cfg.channels
        )));
    }
    if h < cfg.min_side() || w < cfg.min_side() {
        return Err(Error::Input(format!(
            "{w}x{h} is too small: the network needs at least {0}x{0}",
            cfg.min_side()
        )));
    }
    if values.len() != channels * h * w {
        return Err(Error::Input(format!(
            "{} values for {channels}x{h}x{w}",
            values.len()
        )));
    }
    Ok(Tensor::from_data(
        TensorData::new(values, [1, channels, h, w]),
        device,
    ))
}

/// The LSTM-CNN fed one frame at a time.
pub struct LstmStream<'a> {
    net: &'a LstmCnn,
    state: Option<LstmState>,
}

impl<'a> LstmStream<'a> {
    /// A stream starting from the zero state (as at test time).
    pub fn new(net: &'a LstmCnn) -> Self {
        LstmStream { net, state: None }
    }

    /// Logits `[N, 2, H, W]` for the next frame `[N, C, H, W]`.
    pub fn push(&mut self, frame: Tensor<4>) -> Tensor<4> {
        let [n, _, h, w] = frame.dims();
        let state = match self.state.take() {
            Some(s) => s,
            None => self.net.zero_state(n, h, w, &frame.device()),
        };
        let (logits, next) = self.net.step(frame, state);
        self.state = Some(next);
        logits
    }
}

/// The MF-CNN over a sliding window: each new frame's trunk is computed once and kept for
/// the next `window - 1` windows. Until `window` frames have been seen, the window is filled
/// with copies of the first frame's features.
pub struct MfStream<'a> {
    net: &'a MfCnn,
    features: VecDeque<Tensor<4>>,
}

impl<'a> MfStream<'a> {
    /// An empty stream.
    pub fn new(net: &'a MfCnn) -> Self {
        MfStream {
            net,
            features: VecDeque::new(),
        }
    }

    /// Logits `[N, 2, H, W]` for the window ending at the new frame `[N, C, H, W]`.
    pub fn push(&mut self, frame: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = frame.dims();
        let f = self.net.trunk.forward(frame);
        let window = self.net.window();
        if self.features.is_empty() {
            for _ in 0..window.saturating_sub(1) {
                self.features.push_back(f.clone());
            }
        }
        self.features.push_back(f);
        while self.features.len() > window {
            self.features.pop_front();
        }
        let cat = Tensor::cat(self.features.iter().cloned().collect(), 1);
        self.net.head(cat, h, w)
    }
}

/// Any network fed one frame at a time, liquid probabilities out: the CNN frame by frame, the
/// MF-CNN over its sliding window ([`MfStream`]), the LSTM-CNN with its state ([`LstmStream`]).
pub enum Streamer<'a> {
    /// The single-frame CNN.
    Cnn(&'a Cnn),
    /// The MF-CNN's window.
    MfCnn(MfStream<'a>),
    /// The LSTM-CNN's state.
    Lstm(LstmStream<'a>),
}

impl<'a> Streamer<'a> {
    /// A stream at its start (the LSTM-CNN's zero state, the MF-CNN's empty window).
    pub fn new(net: &'a Net) -> Self {
        match net {
            Net::Cnn(m) => Streamer::Cnn(m),
            Net::MfCnn(m) => Streamer::MfCnn(MfStream::new(m)),
            Net::Lstm(m) => Streamer::Lstm(LstmStream::new(m)),
        }
    }

    /// Logits `[1, 2, H, W]` for the next frame `[1, C, H, W]`.
    pub fn logits(&mut self, frame: Tensor<4>) -> Tensor<4> {
        match self {
            Streamer::Cnn(m) => m.forward(frame),
            Streamer::MfCnn(s) => s.push(frame),
            Streamer::Lstm(s) => s.push(frame),
        }
    }

    /// The logits of the next frame `[1, C, H, W]` (channel-major, as [`Streamer::logits`])
    /// and the liquid probability per pixel, row-major (the two classes' softmax,
    /// `1 / (1 + e^(l0 - l1))`).
    pub fn push(&mut self, frame: Tensor<4>) -> Result<(Vec<f32>, Vec<f32>)> {
        let [_, _, h, w] = frame.dims();
        let l = self
            .logits(frame)
            .to_data()
            .try_to_vec::<f32>()
            .map_err(|e| Error::Input(format!("reading the logits: {e:?}")))?;
        let n = w * h;
        let p = (0..n)
            .map(|i| 1.0 / (1.0 + (l[i] - l[n + i]).exp()))
            .collect();
        Ok((l, p))
    }
}
