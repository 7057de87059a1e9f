"""Label-preserving augmentation of training items, as ``liquids_data::augment``: a
left-right mirror, a colour jitter and a sensor's blur and noise, drawn once per item from the
run's seed and the item's position in the run (its count of items read before it), applied
alike to each of its frames. The mirror and the colour jitter are bit for bit Rust's (the same
ChaCha8 stream, the same float32 operations); blur and noise agree to float rounding
(``exp``, ``ln`` and ``cos`` are the platform's).

Also the run's data order, as ``liquids_data::reader::shuffled`` and
``training::batch::item_at``: item ``p`` of a run is entry ``p mod n`` of epoch ``p // n``'s
seeded permutation.
"""

import math
from typing import Dict, List

import numpy as np

from ._rng import ChaCha8, derive_seed

#: The largest values ``Augment::validate`` allows.
MAX_COLOUR_JITTER, MAX_BLUR, MAX_NOISE = 0.5, 3.0, 0.2


def shuffled(n: int, seed: int) -> List[int]:
    """``liquids_data::reader::shuffled``: a seeded Fisher-Yates permutation of ``0..n``."""
    v = list(range(n))
    rng = ChaCha8.seed_from_u64(seed)
    for i in range(n - 1, 0, -1):
        j = rng.range_i64(0, i)
        v[i], v[j] = v[j], v[i]
    return v


class Order:
    """The item read at each position of a run: epoch ``p // n`` is a seeded permutation."""

    def __init__(self, n: int, seed: int):
        self.n, self.seed, self._epoch, self._perm = n, seed, None, None

    def __call__(self, p: int) -> int:
        epoch = p // self.n
        if epoch != self._epoch:
            self._epoch, self._perm = epoch, shuffled(self.n, derive_seed(self.seed, epoch))
        return self._perm[p % self.n]


def _uniform_f32(rng: ChaCha8) -> np.float32:
    """``rng.random::<f32>()``: 24 random bits times 2^-24."""
    return np.float32(rng.next_u32() >> 8) * np.float32(1.0 / (1 << 24))


_AUGMENT_STREAM = 0x6175_676D_656E_74


def draw(aug: Dict, seed: int, position: int) -> Dict:
    """``Augment::draw``: the item's mirror, channel gains, offset, blur sigma and noise."""
    rng = ChaCha8.seed_from_u64(derive_seed(seed ^ _AUGMENT_STREAM, position))
    flip = rng.next_u64() < (1 << 63) and bool(aug.get("flip"))
    j = np.float32(aug.get("colour", 0.0))
    one, two = np.float32(1.0), np.float32(2.0)
    gain = [one + j * (two * _uniform_f32(rng) - one) for _ in range(3)]
    offset = np.float32(0.5) * j * (two * _uniform_f32(rng) - one)
    sigma = noise = np.float32(0.0)
    noise_seed = 0
    if aug.get("blur", 0.0) > 0 or aug.get("noise", 0.0) > 0:
        sigma = np.float32(aug.get("blur", 0.0)) * _uniform_f32(rng)
        noise = np.float32(aug.get("noise", 0.0)) * _uniform_f32(rng)
        noise_seed = rng.next_u64()
    return {"flip": flip, "gain": gain, "offset": offset, "sigma": sigma, "noise": noise, "noise_seed": noise_seed}


def _blur(plane: np.ndarray, sigma: float) -> np.ndarray:
    r = int(math.ceil(3.0 * sigma))
    i = np.arange(-r, r + 1, dtype=np.float32)
    k = np.exp(-(i * i) / np.float32(2.0 * sigma * sigma)).astype(np.float32)
    k /= k.sum(dtype=np.float32)
    h, w = plane.shape
    pad = np.pad(plane, ((0, 0), (r, r)), mode="edge")
    tmp = sum(k[j] * pad[:, j : j + w] for j in range(2 * r + 1))
    pad = np.pad(tmp, ((r, r), (0, 0)), mode="edge")
    return sum(k[j] * pad[j : j + h, :] for j in range(2 * r + 1)).astype(np.float32)


def apply(aug: Dict, x: np.ndarray, y: np.ndarray, seed: int, position: int):
    """``Augment::apply`` on an item's frames ``x`` ``[T, C, H, W]`` and targets ``[T, H, W]``
    (new arrays)."""
    if not (aug.get("flip") or aug.get("colour", 0) or aug.get("blur", 0) or aug.get("noise", 0)):
        return x, y
    d = draw(aug, seed, position)
    x, y = x.astype(np.float32, copy=True), y.copy()
    if d["flip"]:
        x, y = np.ascontiguousarray(x[..., ::-1]), np.ascontiguousarray(y[..., ::-1])
    rgb = x.shape[1] == 3
    if rgb and aug.get("colour", 0.0) > 0:
        for c in range(3):
            x[:, c] = np.clip(x[:, c] * d["gain"][c] + d["offset"], 0.0, 1.0)
    if rgb and d["sigma"] > 0:
        for t in range(x.shape[0]):
            for c in range(3):
                x[t, c] = _blur(x[t, c], float(d["sigma"]))
    if rgb and d["noise"] > 0:
        rng = ChaCha8.seed_from_u64(d["noise_seed"])
        flat = x.reshape(-1)
        for k in range(flat.size):
            u1 = np.float32(1.0) - _uniform_f32(rng)
            u2 = _uniform_f32(rng)
            z = np.sqrt(np.float32(-2.0) * np.log(u1)) * np.cos(np.float32(2 * math.pi) * u2)
            flat[k] = min(max(flat[k] + d["noise"] * np.float32(z), 0.0), 1.0)
    return x, y
