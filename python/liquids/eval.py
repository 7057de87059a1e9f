"""Pixel precision and recall at slack, as ``liquids eval`` computes them (spec section 7),
in numpy and scipy, for scoring your own models in Python.

For a threshold ``t`` (``k / 100``, ``k = 0..100``), ``P = {p >= t}`` and ``G`` the truth: a
predicted pixel is *correct* when a truth pixel lies within Euclidean distance ``n`` (the
slack); a truth pixel is *found* when a predicted pixel lies within ``n``. Counts are summed over
frames before dividing (micro-average). :func:`score_dirs` with :func:`write_report` gives the
same ``pr.csv`` and ``summary.json`` as ``liquids eval --predictions P --labels L``.
"""

import json
import math
from pathlib import Path
from typing import Iterable, List, Optional, Sequence, Tuple

import numpy as np
from PIL import Image
from scipy import ndimage

from . import labels as lab
from .errors import LiquidsError

THRESHOLDS = 101
DEFAULT_SLACKS = (0.0, 1.0, 2.0, 4.0, 8.0)
_T = np.arange(THRESHOLDS, dtype=np.float64) / 100.0
DEFINITION = (
    "Pixel precision and recall at slack n (Euclidean distance): a predicted pixel "
    "(p >= t) is correct if a truth pixel lies within n; a truth pixel is found if a "
    "predicted one lies within n; counts summed over all frames before dividing. "
    "Empty cells (null) are undefined (no predictions or no truth)."
)


def bins(prob: np.ndarray) -> np.ndarray:
    """Threshold index of each probability: the largest ``k`` with ``k / 100 <= p`` (0 for
    ``p <= 0`` or NaN, 100 for ``p >= 1``)."""
    p = np.asarray(prob, dtype=np.float64)
    k = np.clip(np.floor(np.nan_to_num(p, nan=0.0) * 100.0), 0, 100).astype(np.int64)
    for _ in range(2):  # floor(p * 100) can be one off the exact k / 100 comparison
        k = np.where((k < 100) & (_T[np.minimum(k + 1, 100)] <= p), k + 1, k)
        k = np.where((k > 0) & (_T[k] > p), k - 1, k)
    return np.where(np.isnan(p) | (p <= 0), 0, k)


def _disk(s: float) -> np.ndarray:
    r = int(math.floor(s))
    d = np.arange(-r, r + 1)
    return (d[None, :] ** 2 + d[:, None] ** 2) <= s * s


class Counts:
    """Counts at one slack level, per threshold index."""

    def __init__(self, slack: float):
        self.slack = float(slack)
        self.correct = np.zeros(THRESHOLDS, dtype=np.int64)
        self.predicted = np.zeros(THRESHOLDS, dtype=np.int64)
        self.found = np.zeros(THRESHOLDS, dtype=np.int64)
        self.truth = 0

    def precision(self, k: int) -> Optional[float]:
        return float(self.correct[k] / self.predicted[k]) if self.predicted[k] > 0 else None

    def recall(self, k: int) -> Optional[float]:
        return float(self.found[k] / self.truth) if self.truth > 0 else None

    def f1(self, k: int) -> Optional[float]:
        p, r = self.precision(k), self.recall(k)
        if p is None or r is None:
            return None
        return 2.0 * p * r / (p + r) if p + r > 0.0 else 0.0

    def summary(self) -> dict:
        """Best F1 and its threshold, average precision, P/R at 0.5 (``liquids eval``'s)."""
        best = None
        for k in range(THRESHOLDS):
            f = self.f1(k)
            if f is not None and (best is None or f > best[0]):
                best = (f, k)
        ap = None
        if self.truth > 0:
            ap = 0.0
            for k in range(THRESHOLDS):
                r = self.recall(k) or 0.0
                r_next = (self.recall(k + 1) or 0.0) if k + 1 < THRESHOLDS else 0.0
                ap += (r - r_next) * (self.precision(k) or 0.0)
        return {
            "slack": self.slack,
            "best_f1": best[0] if best else None,
            "best_threshold": float(_T[best[1]]) if best else None,
            "average_precision": ap,
            "precision_at_half": self.precision(50),
            "recall_at_half": self.recall(50),
            "truth_pixels": int(self.truth),
        }


class Accumulator:
    """Counts over many frames at some slack levels (pixels)."""

    def __init__(self, slacks: Sequence[float] = DEFAULT_SLACKS):
        self.counts = [Counts(s) for s in slacks]
        self.frames = 0

    def add(self, prob: np.ndarray, truth: np.ndarray):
        """Adds one frame: ``prob`` ``H x W`` in [0, 1] and ``truth`` ``H x W`` bool."""
        prob, truth = np.asarray(prob), np.asarray(truth, dtype=bool)
        if prob.shape != truth.shape or prob.ndim != 2:
            raise ValueError(f"prediction {prob.shape} and truth {truth.shape} must be the same H x W")
        b = bins(prob)
        all_ = np.bincount(b.reshape(-1), minlength=THRESHOLDS)
        if truth.any():
            # Exact squared distance to the nearest truth pixel, from its indices.
            idx = ndimage.distance_transform_edt(~truth, return_distances=False, return_indices=True)
            yy, xx = np.indices(truth.shape)
            d2 = ((idx[0] - yy) ** 2 + (idx[1] - xx) ** 2).astype(np.float64)
        else:
            d2 = np.full(truth.shape, np.inf)
        for c in self.counts:
            s2 = c.slack * c.slack
            hc = np.bincount(b[d2 <= s2], minlength=THRESHOLDS)
            best = ndimage.maximum_filter(b, footprint=_disk(c.slack), mode="constant", cval=-1)
            hf = np.bincount(best[truth], minlength=THRESHOLDS)
            # A pixel of bin b counts for every threshold k <= b.
            c.predicted += np.cumsum(all_[::-1])[::-1]
            c.correct += np.cumsum(hc[::-1])[::-1]
            c.found += np.cumsum(hf[::-1])[::-1]
            c.truth += int(truth.sum())
        self.frames += 1

    def merge(self, other: "Accumulator"):
        for c, o in zip(self.counts, other.counts):
            c.correct += o.correct
            c.predicted += o.predicted
            c.found += o.found
            c.truth += o.truth
        self.frames += other.frames


def read_truth(path, task: str = "detection") -> np.ndarray:
    """The truth mask of a label PNG: visible liquid for detection, all liquid for tracking
    and both (values checked)."""
    labels = lab.decode_labels(path)
    return labels.visible == lab.LIQUID if task == "detection" else labels.liquid


def read_probability(path) -> np.ndarray:
    """A liquid-probability map: an 8- or 16-bit grey PNG (full scale = 1) or a float32
    ``.npy`` of ``H x W`` (or ``1 x 1 x H x W`` probabilities, or ``1 x 2 x H x W`` logits)."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        try:
            v = np.load(path)
        except (OSError, ValueError) as e:
            raise LiquidsError(path, f"not a .npy file ({e})") from None
        if v.dtype != np.float32:
            raise LiquidsError(path, f"{v.dtype} array: only float32 is supported")
        if v.ndim == 2:
            return v
        if v.shape[:2] == (1, 1) and v.ndim == 4:
            return v[0, 0]
        if v.shape[:2] == (1, 2) and v.ndim == 4:
            d = v[0, 0] - v[0, 1]  # float32, as the Rust scorer
            e = np.exp(d.astype(np.float64)).astype(np.float32)
            return np.float32(1.0) / (np.float32(1.0) + e)
        raise LiquidsError(path, f"shape {v.shape}: expected H x W probabilities or 1 x 2 x H x W logits")
    try:
        with Image.open(path) as im:
            mode, a = im.mode, np.asarray(im)
    except (OSError, ValueError) as e:
        raise LiquidsError(path, f"not a readable image ({e})") from None
    if mode == "L":
        return a.astype(np.float32) / np.float32(255.0)
    if mode in ("I;16", "I;16B", "I;16L", "I") and a.max(initial=0) <= 65535:
        return a.astype(np.float32) / np.float32(65535.0)
    raise LiquidsError(path, f"{mode} image: probabilities must be 8- or 16-bit grey")


def pair_files(predictions, labels) -> List[Tuple[Path, Path]]:
    """Pairs every label ``X.png`` of ``labels`` with ``X.png`` or ``X.npy`` of ``predictions``."""
    predictions, labels = Path(predictions), Path(labels)
    names = sorted(p for p in labels.iterdir() if p.suffix == ".png")
    if not names:
        raise LiquidsError(labels, "no label .png files")
    pairs = []
    for l in names:
        png, npy = predictions / f"{l.stem}.png", predictions / f"{l.stem}.npy"
        p = png if png.exists() else npy if npy.exists() else None
        if p is None:
            raise LiquidsError(png, f"no prediction for label {l}")
        pairs.append((p, l))
    return pairs


def score_pairs(pairs: Iterable[Tuple[Path, Path]], task="detection", slacks=DEFAULT_SLACKS) -> Accumulator:
    """Scores (prediction, label) file pairs."""
    acc = Accumulator(slacks)
    for p, l in pairs:
        truth = read_truth(l, task)
        prob = read_probability(p)
        if prob.shape != truth.shape:
            raise LiquidsError(
                p, f"prediction is {prob.shape[1]}x{prob.shape[0]}, its label {l} is {truth.shape[1]}x{truth.shape[0]}"
            )
        acc.add(prob, truth)
    return acc


def score_dirs(predictions, labels, task="detection", slacks=DEFAULT_SLACKS) -> Accumulator:
    """``liquids eval --predictions P --labels L --task T``'s counts."""
    return score_pairs(pair_files(predictions, labels), task, slacks)


def _rust_float(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else repr(float(v))


def pr_csv(acc: Accumulator) -> str:
    """``pr.csv``, byte for byte as ``liquids eval`` writes it."""
    opt = lambda v: "" if v is None else f"{v:.6f}"
    rows = ["slack,threshold,correct,predicted,found,truth,precision,recall"]
    for c in acc.counts:
        for k in range(THRESHOLDS):
            rows.append(
                f"{_rust_float(c.slack)},{_T[k]:.2f},{c.correct[k]},{c.predicted[k]},{c.found[k]},"
                f"{c.truth},{opt(c.precision(k))},{opt(c.recall(k))}"
            )
    return "\n".join(rows) + "\n"


def summary(acc: Accumulator) -> dict:
    """``summary.json``'s content."""
    return {"frames": acc.frames, "slacks": [c.summary() for c in acc.counts], "definition": DEFINITION}


def write_report(acc: Accumulator, out) -> dict:
    """Writes ``out/pr.csv`` and ``out/summary.json``; returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "pr.csv").write_text(pr_csv(acc))
    s = summary(acc)
    (out / "summary.json").write_text(json.dumps(s, indent=2))
    return s
