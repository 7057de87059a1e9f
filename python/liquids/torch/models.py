"""The three networks of Schenck & Fox (2016) as ``torch.nn.Module``s, written from the layer
table of the spec (section 4), with our parameter names, so that ``load`` reads a
``weights.safetensors`` of ``liquids train`` and :func:`save` writes one ``liquids predict``
reads.

- Trunk: per layer a conv (32 kernels; 5x5, 5x5, 5x5, 5x5, 17x17; "same" padding), then a
  max-pool of the same kernel (stride 2 for the first two, else 1; "same" padding), then ReLU.
  Detection uses 5 layers, tracking 3.
- CNN: trunk, two 1x1 convs of 64 (each + ReLU), a 16x16 deconvolution of stride 4 (padding 6)
  back to the input size (cropped to it); logits ``[N, 2, H, W]``, channel 1 liquid.
- MF-CNN: every frame of a window through the same trunk, features concatenated channel-wise
  (oldest first), then the CNN's head; predicts the last frame.
- LSTM-CNN: the CNN with its first 1x1 layer replaced by a convolutional LSTM (1x1 kernels,
  20 per gate, gate order i, f, o, g) whose inputs are the trunk features, the previous
  softmax output through three convs (20 kernels 5x5, each + max-pool + ReLU, strides
  2, 2, 1), and the previous hidden state.

Shapes: images float32 ``[N, C, H, W]`` in [0, 1] (C = 3 RGB, 4 segmented one-hot).
"""

import json
import os
from pathlib import Path
from typing import Optional, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from .. import shipped
from .. import weights as wio
from ..weights import NetConfig

FEATURES, RECURRENT, GATE, HIDDEN, CLASSES = 32, 20, 20, 64, 2
KERNELS = (5, 5, 5, 5, 17)


def _conv(cin, cout, k):
    return nn.Conv2d(cin, cout, k, padding=k // 2)


def _conv_pool_relu(conv: nn.Conv2d, x, k: int, stride: int):
    return F.relu(F.max_pool2d(conv(x), k, stride, k // 2))


class Trunk(nn.Module):
    """``[N, C, H, W]`` -> ``[N, 32, ~H/4, ~W/4]``."""

    def __init__(self, channels: int = 3, layers: int = 5):
        super().__init__()
        self.kernels = KERNELS[:layers]
        self.convs = nn.ModuleList(_conv(channels if i == 0 else FEATURES, FEATURES, k) for i, k in enumerate(self.kernels))

    def forward(self, x):
        for i, (c, k) in enumerate(zip(self.convs, self.kernels)):
            x = _conv_pool_relu(c, x, k, 2 if i < 2 else 1)
        return x


class Upsample(nn.Module):
    """``[N, 64, h, w]`` -> ``[N, 2, H, W]``: the 16x16 stride-4 deconvolution, cropped."""

    def __init__(self, cin: int = HIDDEN):
        super().__init__()
        self.deconv = nn.ConvTranspose2d(cin, CLASSES, 16, stride=4, padding=6)

    def forward(self, x, h: int, w: int):
        return self.deconv(x)[:, :, :h, :w]


class _Net(nn.Module):
    config: NetConfig

    def save(self, path):
        """Writes ``weights.safetensors`` with our metadata (``liquids predict`` reads it)."""
        save(self, path)


class Cnn(_Net):
    """Single-frame CNN: ``[N, C, H, W]`` -> logits ``[N, 2, H, W]``."""

    def __init__(self, channels: int = 3, layers: int = 5):
        super().__init__()
        self.config = NetConfig("cnn", channels, layers, 32)
        self.trunk = Trunk(channels, layers)
        self.fc1, self.fc2 = _conv(FEATURES, HIDDEN, 1), _conv(HIDDEN, HIDDEN, 1)
        self.up = Upsample()

    def forward(self, x):
        f = F.relu(self.fc2(F.relu(self.fc1(self.trunk(x)))))
        return self.up(f, x.shape[2], x.shape[3])


class MfCnn(_Net):
    """Multi-frame CNN: ``[N, window, C, H, W]`` (oldest first) -> logits ``[N, 2, H, W]`` of
    the last frame."""

    def __init__(self, channels: int = 3, layers: int = 5, window: int = 32):
        super().__init__()
        self.config = NetConfig("mfcnn", channels, layers, window)
        self.window = window
        self.trunk = Trunk(channels, layers)
        self.fc1, self.fc2 = _conv(FEATURES * window, HIDDEN, 1), _conv(HIDDEN, HIDDEN, 1)
        self.up = Upsample()

    def head(self, features, h: int, w: int):
        """Concatenated trunk features ``[N, window * 32, h', w']`` -> logits ``[N, 2, h, w]``."""
        return self.up(F.relu(self.fc2(F.relu(self.fc1(features)))), h, w)

    def forward(self, x):
        n, t, c, h, w = x.shape
        if t != self.window:
            raise ValueError(f"{t} frames, the MF-CNN's window is {self.window}")
        f = self.trunk(x.reshape(n * t, c, h, w))
        return self.head(f.reshape(n, t * FEATURES, *f.shape[2:]), h, w)


class LstmCnn(_Net):
    """CNN with a convolutional LSTM: ``[T, N, C, H, W]`` -> logits ``[T, N, 2, H, W]``."""

    def __init__(self, channels: int = 3, layers: int = 5):
        super().__init__()
        self.config = NetConfig("lstm", channels, layers, 32)
        self.trunk = Trunk(channels, layers)
        self.recur = nn.ModuleList([_conv(CLASSES, RECURRENT, 5), _conv(RECURRENT, RECURRENT, 5), _conv(RECURRENT, RECURRENT, 5)])
        self.gates = _conv(FEATURES + RECURRENT + GATE, 4 * GATE, 1)
        self.fc2, self.up = _conv(GATE, HIDDEN, 1), Upsample()

    def feedback(self, y):
        """The previous softmax output ``[N, 2, H, W]`` through the three recurrent convs."""
        for i, c in enumerate(self.recur):
            y = _conv_pool_relu(c, y, 5, 2 if i < 2 else 1)
        return y

    def zero_state(self, n: int, h: int, w: int, features_hw: Tuple[int, int], device=None):
        """The test-time start: zero cell and hidden state, zero previous output."""
        z = torch.zeros(n, GATE, *features_hw, device=device)
        return z, z.clone(), torch.zeros(n, CLASSES, h, w, device=device)

    def step_features(self, feats, state, h: int, w: int):
        """One step from trunk features ``[N, 32, h', w']`` and ``state = (cell, hidden,
        previous softmax)``: ``(logits [N, 2, h, w], next state)``."""
        cell, hidden, y = state
        i, f, o, g = self.gates(torch.cat([feats, self.feedback(y), hidden], 1)).chunk(4, 1)
        cell = torch.sigmoid(f) * cell + torch.sigmoid(i) * torch.tanh(g)
        hidden = torch.sigmoid(o) * torch.tanh(cell)
        logits = self.up(F.relu(self.fc2(hidden)), h, w)
        return logits, (cell, hidden, F.softmax(logits, 1))

    def step(self, frame, state=None):
        """One frame ``[N, C, H, W]`` (``state`` None: the zero state): ``(logits, state)``."""
        n, _, h, w = frame.shape
        feats = self.trunk(frame)
        if state is None:
            state = self.zero_state(n, h, w, feats.shape[2:], frame.device)
        return self.step_features(feats, state, h, w)

    def forward(self, x, first=None):
        """``first``: the recurrent output fed at step 0 (the one-hot truth of frame 0 in
        training, zeros when None, as at test time)."""
        t_len, n, c, h, w = x.shape
        feats = self.trunk(x.reshape(t_len * n, c, h, w))
        feats = feats.reshape(t_len, n, *feats.shape[1:])
        cell, hidden, y = self.zero_state(n, h, w, feats.shape[3:], x.device)
        if first is not None:
            y = first
        state, out = (cell, hidden, y), []
        for t in range(t_len):
            logits, state = self.step_features(feats[t], state, h, w)
            out.append(logits)
        return torch.stack(out)


def build(cfg: NetConfig) -> _Net:
    """A network of ``cfg`` with PyTorch's default initialisation."""
    cfg.validate()
    if cfg.kind == "cnn":
        return Cnn(cfg.channels, cfg.layers)
    if cfg.kind == "mfcnn":
        return MfCnn(cfg.channels, cfg.layers, cfg.window)
    return LstmCnn(cfg.channels, cfg.layers)


def load(path, kind: Optional[str] = None) -> _Net:
    """The network in ``path``: a shipped network's name (``"e1-lstm"``, :mod:`liquids.shipped`),
    a ``weights.safetensors``, a checkpoint directory holding one, or a run directory (its
    latest checkpoint). ``kind`` (cnn, mfcnn, lstm), when given, must match the file; a file of
    another kind raises, saying which it holds; a name that is neither a path nor shipped
    raises, listing the shipped names."""
    path = checkpoint_file(path)
    tensors, meta = wio.read(path)
    cfg = wio.config_of(path, tensors, meta, kind)
    net = build(cfg)
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    missing = sorted(set(expected) - set(tensors))
    extra = sorted(set(tensors) - set(expected))
    shaped = [f"{k} is {list(tensors[k].shape)}, expected {list(s)}" for k, s in expected.items() if k in tensors and tensors[k].shape != s]
    if missing or extra or shaped:
        parts = ([f"missing {', '.join(missing)}"] if missing else []) + ([f"unexpected {', '.join(extra)}"] if extra else []) + (
            [f"mis-shaped {'; '.join(shaped)}"] if shaped else []
        )
        raise wio.LiquidsError(path, f"weights do not fit the {cfg.kind} network: {'; '.join(parts)}")
    net.load_state_dict({k: torch.from_numpy(v) for k, v in tensors.items()})
    return net


def save(net: _Net, path):
    """Writes ``net``'s weights with our metadata, as ``liquids train`` does."""
    tensors = {k: v.detach().cpu().float().numpy() for k, v in net.state_dict().items()}
    wio.write(path, tensors, net.config.metadata())


def checkpoint_file(path) -> Path:
    """The ``weights.safetensors`` a path names: the file itself, a checkpoint directory, or a
    run directory (the checkpoint its ``latest.json`` names), or a shipped network's name."""
    if shipped.is_name(path):
        path = shipped.path(path)
    p = Path(path)
    if not p.exists() and isinstance(path, str) and os.sep not in path and not path.endswith(".safetensors"):
        shipped.entry(path)  # neither a path nor a shipped name: raises, listing the names
    if not p.is_dir():
        return p
    if (p / "weights.safetensors").is_file():
        return p / "weights.safetensors"
    latest = p / "latest.json"
    try:
        name = json.loads(latest.read_text())["checkpoint"]
    except FileNotFoundError:
        raise wio.LiquidsError(p, "neither weights.safetensors nor a run's latest.json") from None
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise wio.LiquidsError(latest, f"not a run's latest.json ({e})") from None
    return p / name / "weights.safetensors"


@torch.no_grad()
def predict_sequence(net: _Net, frames) -> torch.Tensor:
    """Logits ``[T, 2, H, W]`` of a sequence of frames ``[T, C, H, W]``, as ``liquids predict``
    streams them: the CNN frame by frame; the MF-CNN over the window ending at each frame,
    the window filled with copies of the first frame's features until it is full; the
    LSTM-CNN from the zero state, one frame at a time."""
    frames = torch.as_tensor(frames)
    _, _, h, w = frames.shape
    if isinstance(net, Cnn):
        return torch.cat([net(f[None]) for f in frames])
    if isinstance(net, MfCnn):
        out, window = [], []
        for f in frames:
            feats = net.trunk(f[None])
            if not window:
                window = [feats] * (net.window - 1)
            window = (window + [feats])[-net.window :]
            out.append(net.head(torch.cat(window, 1), h, w))
        return torch.cat(out)
    state, out = None, []
    for f in frames:
        logits, state = net.step(f[None], state)
        out.append(logits)
    return torch.cat(out)


def probability(logits) -> torch.Tensor:
    """Liquid probability ``[.., H, W]`` of logits ``[.., 2, H, W]`` (softmax, channel 1)."""
    return torch.softmax(logits, dim=-3)[..., 1, :, :]
