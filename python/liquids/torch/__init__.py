"""PyTorch side of the package (needs ``torch``): the networks (:mod:`liquids.torch.models`)
and our training readers as ``torch.utils.data.Dataset``s, giving the same arrays as the Rust
readers for the same index and seed."""

try:
    import torch
except ImportError as e:  # pragma: no cover - depends on the environment
    raise ImportError("liquids.torch needs PyTorch: pip install torch") from e

from torch.utils.data import Dataset as _TorchDataset

from .. import data as _data
from . import models
from .models import Cnn, LstmCnn, MfCnn, load, predict_sequence, probability, save


class _Wrapped(_TorchDataset):
    reader: _data._Reader

    def __len__(self):
        return len(self.reader)

    def __getitem__(self, i):
        x, y = self.reader[i]
        return torch.from_numpy(x), torch.from_numpy(y.astype("int64"))


class FrameDataset(_Wrapped):
    """Single frames for the CNN: ``(input [C, H, W] float32, target [H, W] int64)``; with
    ``crop``, a ``crop x crop`` cut near liquid fixed by ``(seed, index)`` (the paper's 160x160
    pre-training)."""

    def __init__(self, sequences, task="detection", crop=None, seed=0):
        self.reader = _data.FrameReader(sequences, task, crop, seed)


class WindowDataset(_Wrapped):
    """Windows of the last ``window`` frames for the MF-CNN: ``([T, C, H, W], [T, H, W])``,
    oldest first (the network predicts the last)."""

    def __init__(self, sequences, window, task="detection", crop=None, seed=0):
        self.reader = _data.WindowReader(sequences, window, task, crop, seed)


class SequenceDataset(_Wrapped):
    """Runs of ``length`` frames for the LSTM-CNN: ``([T, C, H, W], [T, H, W])``; batch them
    with :func:`time_major` for ``LstmCnn.forward``'s ``[T, N, C, H, W]``."""

    def __init__(self, sequences, length, stride=None, task="detection", crop=None, seed=0):
        self.reader = _data.SequenceReader(sequences, length, stride, task, crop, seed)


def time_major(batch):
    """A ``DataLoader`` ``collate_fn`` for :class:`SequenceDataset`: ``([T, N, C, H, W],
    [T, N, H, W])``."""
    xs, ys = zip(*batch)
    return torch.stack(xs, 1), torch.stack(ys, 1)


def weighted_loss(logits, target, positive=1.0, negative=0.1):
    """The paper's per-pixel softmax loss: weight ``positive`` on liquid pixels and
    ``negative`` elsewhere, normalised by the sum of weights (logits ``[N, 2, H, W]``, target
    ``[N, H, W]``)."""
    w = torch.tensor([negative, positive], dtype=logits.dtype, device=logits.device)
    return torch.nn.functional.cross_entropy(logits, target, weight=w)


__all__ = [
    "Cnn", "MfCnn", "LstmCnn", "load", "save", "predict_sequence", "probability", "models",
    "FrameDataset", "WindowDataset", "SequenceDataset", "time_major", "weighted_loss",
]
