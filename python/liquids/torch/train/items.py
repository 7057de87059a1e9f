"""The items of a run (``training::batch``): the reader ``liquids train`` builds, each item
augmented as the one at its position, and the distributed sampler that gives each rank its
share of every iteration's global batch."""

from typing import Dict

import numpy as np
import torch

from ... import augment
from ...data import Dataset, FrameReader, SequenceReader, WindowReader
from .config import TrainError

def training_sequences(ds: Dataset, cfg: Dict):
    seqs = ds.split(cfg["split"], "train")
    negatives = [s for s in seqs if not s.liquid]
    return seqs + negatives * (int(cfg.get("negative_repeat", 1)) - 1)


def reader_for(cfg: Dict, ds: Dataset):
    """The reader ``liquids train`` builds for ``cfg`` (``training::batch::items_for``)."""
    seqs = training_sequences(ds, cfg)
    if not seqs:
        raise TrainError(f"{cfg['dataset']}: no training sequences for {cfg['split']}")
    kind, task, crop, seed = cfg["net"]["kind"], cfg["task"], cfg["crop"], cfg["seed"]
    if kind == "cnn":
        r = FrameReader(seqs, task=task, crop=crop, seed=seed)
    elif kind == "mfcnn":
        r = WindowReader(seqs, cfg["net"]["window"], task=task, crop=crop, seed=seed)
    else:
        r = SequenceReader(seqs, cfg["unroll"], cfg["unroll"], task=task, crop=crop, seed=seed)
    if len(r) == 0:
        raise TrainError(f"{cfg['dataset']}: no training items (sequences shorter than the window or unroll?)")
    return r


class Items(torch.utils.data.Dataset):
    """Items by ``(position, index)``: the reader's item ``index``, augmented as the item at
    ``position`` of the run: ``x`` ``[T, C, H, W]``, ``y`` ``[T, H, W]`` (``T`` 1 for frames)."""

    def __init__(self, reader, cfg: Dict):
        self.reader, self.aug, self.seed = reader, cfg["augment"], cfg["seed"]

    def __len__(self):
        return len(self.reader)

    def __getitem__(self, key):
        p, i = key
        x, y = self.reader[i]
        if x.ndim == 3:
            x, y = x[None], y[None]
        x, y = augment.apply(self.aug, x, y, self.seed, p)
        return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)), torch.from_numpy(np.asarray(y, dtype=np.int64))


class RunSampler(torch.utils.data.Sampler):
    """The distributed sampler: for each iteration from ``first`` to ``iterations``, this
    rank's share of the global batch, as ``(position, item)`` keys: positions ``items +
    it * batch + k`` for ``k`` in ``rank * batch / world .. (rank + 1) * batch / world``."""

    def __init__(self, n: int, cfg: Dict, items: int, first: int, rank: int, world: int):
        self.order = augment.Order(n, cfg["seed"])
        self.batch, self.first, self.last = cfg["batch"], first, cfg["iterations"]
        self.items, self.per = items, cfg["batch"] // world
        self.lo = rank * self.per

    def __len__(self):
        return (self.last - self.first) * self.per

    def __iter__(self):
        for it in range(self.last - self.first):
            base = self.items + it * self.batch + self.lo
            for k in range(self.per):
                yield base + k, self.order(base + k)


def collate(batch):
    """Items to ``x`` ``[N, T, C, H, W]`` and ``y`` ``[N, T, H, W]``."""
    return torch.stack([b[0] for b in batch]), torch.stack([b[1] for b in batch])
