"""Our datasets, read with numpy and Pillow: ``dataset.json`` (synthetic ``liquids-dataset/1``
or real ``liquids-real/1``), its sequences and the splits of E1-E4, and the training readers of
``liquids_data::reader`` giving the same arrays for the same index and seed.

Layout::

    DATASET/dataset.json                 format, config, simulations, sequences and their splits
    DATASET/sequences/<id>/meta.json     how the sequence was rendered (or imported)
    DATASET/sequences/<id>/rgb/NNNNNN.png     8-bit RGB, NNNNNN the frame number
    DATASET/sequences/<id>/labels/NNNNNN.png  8-bit RGBA labels (:mod:`liquids.labels`)
    DATASET/sequences/<id>/depth/NNNNNN.png   16-bit depth (mm), synthetic only

Arrays are channel-major like the Rust readers: inputs ``C x H x W`` float32 (RGB in [0, 1], or
the segmented one-hot at 130x100 for tracking), targets ``H x W`` uint8 (1 liquid, 0 not).
"""

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence as Seq, Tuple

import numpy as np

from . import labels as lab
from ._rng import ChaCha8, derive_seed
from .errors import LiquidsError

SYNTHETIC_FORMAT = "liquids-dataset/1"
REAL_FORMAT = "liquids-real/1"
EXPERIMENTS = ("e1", "e2", "e3", "e4")
PARTS = ("train", "test")
#: detection: visible liquid from RGB (E1, E2); tracking: all liquid from the segmented map
#: (E3); both: all liquid from RGB (E4).
TASKS = ("detection", "tracking", "both")


def _check(value, valid, what):
    if value not in valid:
        raise ValueError(f"unknown {what} {value!r} (valid: {', '.join(valid)})")
    return value


def _safe_name(s) -> bool:
    return (
        isinstance(s, str)
        and s not in ("", ".", "..")
        and all(c.isascii() and (c.isalnum() or c in "-_.") for c in s)
    )


def read_rgb(path) -> np.ndarray:
    """The ``H x W x 3`` uint8 array of an 8-bit RGB PNG; anything else raises, naming it."""
    return lab.read_image(path, "RGB", "colour frames must be 8-bit RGB")


def rgb_input(rgb: np.ndarray) -> np.ndarray:
    """An ``H x W x 3`` uint8 image as the networks' ``3 x H x W`` float32 input in [0, 1]."""
    return np.ascontiguousarray(np.transpose(rgb, (2, 0, 1)).astype(np.float32) / np.float32(255.0))


@dataclass
class Sequence:
    """One sequence of a dataset: a rendered pour or a real recording."""

    #: Id, also its directory name under ``sequences/``.
    id: str
    #: Its directory.
    dir: Path
    #: Its frame numbers (the file names of ``rgb/`` and ``labels/``).
    frames: range
    #: Frame size ``(width, height)`` in pixels.
    size: Tuple[int, int]
    #: Whether liquid was rendered (a real recording: whether any frame has liquid).
    liquid: bool
    #: Its part (``train``/``test``) in each experiment that uses it.
    splits: Dict[str, str]
    #: The simulation it renders (synthetic only).
    sim: Optional[str] = None
    #: Its entry in ``dataset.json``.
    entry: dict = field(default_factory=dict, repr=False)

    def frame_path(self, kind: str, k: int) -> Path:
        """``DIR/<kind>/NNNNNN.png`` (kind ``rgb``, ``labels``, ``depth`` or ``thermal``)."""
        return self.dir / kind / f"{k:06d}.png"

    def _existing(self, kind: str, k: int) -> Path:
        if k not in self.frames:
            raise IndexError(f"sequence {self.id} has frames {self.frames.start}..{self.frames.stop}, not {k}")
        p = self.frame_path(kind, k)
        if not p.is_file():
            raise LiquidsError(p, f"missing frame {k} of sequence {self.id}")
        return p

    @property
    def meta(self) -> dict:
        """``meta.json``: how it was rendered or imported."""
        p = self.dir / "meta.json"
        try:
            return json.loads(p.read_text())
        except FileNotFoundError:
            raise LiquidsError(p, f"missing meta.json of sequence {self.id}") from None
        except json.JSONDecodeError as e:
            raise LiquidsError(p, f"not JSON ({e})") from None

    def rgb(self, k: int) -> np.ndarray:
        """Colour frame ``k``, ``H x W x 3`` uint8."""
        return read_rgb(self._existing("rgb", k))

    def labels(self, k: int) -> lab.Labels:
        """Decoded labels of frame ``k`` (values checked)."""
        return lab.decode_labels(self._existing("labels", k))

    def sample(self, k: int, task: str = "detection") -> Tuple[np.ndarray, np.ndarray]:
        """Frame ``k`` as a network sees it for ``task`` (``liquids train --task``):
        ``(input C x H x W float32, target H x W uint8)``, as ``liquids_data::reader::load_frame``."""
        _check(task, TASKS, "task")
        lp = self._existing("labels", k)
        labels = lab.decode_labels(lp)
        lh, lw = labels.visible.shape
        if task == "tracking":
            size = lab.TRACKING_SIZE
            x = lab.segmented_input(labels, size)
        else:
            size = (lw, lh)
            rgb = self.rgb(k)
            if rgb.shape[:2] != (lh, lw):
                raise LiquidsError(
                    self.frame_path("rgb", k), f"is {rgb.shape[1]}x{rgb.shape[0]}, its labels are {lw}x{lh}"
                )
            x = rgb_input(rgb)
        y = lab.detection_target(labels, size) if task == "detection" else lab.tracking_target(labels, size)
        return x, y


class Dataset:
    """A dataset opened for reading (``Dataset.open(path)``)."""

    def __init__(self, root: Path, info: dict, sequences: List[Sequence]):
        #: The dataset directory.
        self.root = root
        #: ``dataset.json`` as parsed.
        self.info = info
        #: Every sequence, in dataset order.
        self.sequences = sequences

    @property
    def format(self) -> str:
        return self.info["format"]

    @property
    def is_real(self) -> bool:
        """Real recordings (``liquids real import``) rather than rendered pours."""
        return self.format == REAL_FORMAT

    @property
    def test_sims(self) -> List[str]:
        """The simulations held out, whole, for the test sets (none for real recordings)."""
        return list(self.info.get("test_sims", []))

    @classmethod
    def open(cls, path) -> "Dataset":
        """Opens ``path/dataset.json``; a missing file, bad JSON, an unknown format version or
        an unsafe id raises :class:`LiquidsError` naming ``dataset.json``."""
        root = Path(path)
        p = root / "dataset.json"
        try:
            info = json.loads(p.read_text())
        except FileNotFoundError:
            raise LiquidsError(p, "no dataset.json: not a liquids dataset") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise LiquidsError(p, f"not JSON ({e})") from None
        fmt = info.get("format") if isinstance(info, dict) else None
        if fmt not in (SYNTHETIC_FORMAT, REAL_FORMAT):
            raise LiquidsError(
                p, f"format {fmt!r} is not one this package reads ({SYNTHETIC_FORMAT} or {REAL_FORMAT})"
            )
        try:
            seqs = cls._real(root, info) if fmt == REAL_FORMAT else cls._synthetic(root, info)
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, LiquidsError):
                raise
            raise LiquidsError(p, f"not a {fmt} dataset.json ({type(e).__name__}: {e})") from None
        for s in seqs:
            if not _safe_name(s.id) or (s.sim is not None and not _safe_name(s.sim)):
                raise LiquidsError(p, f"sequence {s.id!r} is not a plain name inside the dataset")
        return cls(root, info, seqs)

    @staticmethod
    def _synthetic(root, info) -> List[Sequence]:
        cfg = info["config"]
        frames = range(int(cfg["frames"][0]), int(cfg["frames"][1]))
        sims = {m["id"] for m in info["sims"]}
        out = []
        for s in info["sequences"]:
            if s["sim"] not in sims:
                raise LiquidsError(
                    root / "dataset.json", f"sequence {s['id']} refers to simulation {s['sim']!r}, which is not listed"
                )
            out.append(
                Sequence(
                    id=s["id"], dir=root / "sequences" / s["id"], frames=frames,
                    size=(int(cfg["width"]), int(cfg["height"])), liquid=bool(s["liquid"]),
                    splits=dict(s.get("splits", {})), sim=s["sim"], entry=s,
                )
            )
        return out

    @staticmethod
    def _real(root, info) -> List[Sequence]:
        return [
            Sequence(
                id=r["id"], dir=root / "sequences" / r["id"], frames=range(int(r["frames"])),
                size=(int(r["width"]), int(r["height"])), liquid=bool(r["liquid"]),
                splits=dict(r.get("splits", {})), entry=r,
            )
            for r in info["recordings"]
        ]

    def split(self, experiment: str, part: str) -> List[Sequence]:
        """The sequences of ``part`` (train/test) of ``experiment`` (e1-e4), in dataset order."""
        _check(experiment, EXPERIMENTS, "experiment")
        _check(part, PARTS, "part")
        return [s for s in self.sequences if s.splits.get(experiment) == part]

    def sequence(self, id: str) -> Sequence:
        for s in self.sequences:
            if s.id == id:
                return s
        raise KeyError(f"{self.root}: no sequence {id!r}")

    def __len__(self):
        return len(self.sequences)

    def __repr__(self):
        kind = "real" if self.is_real else "synthetic"
        return f"Dataset({str(self.root)!r}, {kind}, {len(self.sequences)} sequences)"


# ---- crops, as liquids_data::reader::crop_origin / crop_at ---------------------------------


def crop_origin(target: np.ndarray, size: int, rng: ChaCha8) -> Optional[Tuple[int, int]]:
    """Top-left corner of a ``size x size`` crop centred on a random liquid pixel of ``target``
    (``H x W``), shifted by up to a quarter of the size and kept inside; a random centre when
    there is no liquid; ``None`` when the image is smaller than ``size``."""
    h, w = target.shape
    if w < size or h < size:
        return None
    liquid = np.flatnonzero(target.reshape(-1) == 1)
    if liquid.size == 0:
        cx = rng.below_u32(w)
        cy = rng.below_u32(h)
    else:
        i = int(liquid[rng.below_u32(liquid.size)])
        j = size // 4
        cx = i % w + rng.range_i64(-j, j)
        cy = i // w + rng.range_i64(-j, j)
    half = size // 2
    return min(max(cx - half, 0), w - size), min(max(cy - half, 0), h - size)


def crop_at(x: np.ndarray, y: np.ndarray, x0: int, y0: int, size: int):
    """The ``size x size`` crop at ``(x0, y0)`` of input ``C x H x W`` and target ``H x W``."""
    return (
        np.ascontiguousarray(x[:, y0 : y0 + size, x0 : x0 + size]),
        np.ascontiguousarray(y[y0 : y0 + size, x0 : x0 + size]),
    )


# ---- the training readers -------------------------------------------------------------------


class _Reader:
    def __init__(self, items, task, crop, seed):
        self.items = items
        self.task = _check(task, TASKS, "task")
        self.crop = crop
        self.seed = int(seed)

    def __len__(self):
        return len(self.items)

    def _rng(self, i):
        return ChaCha8.seed_from_u64(derive_seed(self.seed, i))


class FrameReader(_Reader):
    """Single frames (the CNN), full size or ``crop x crop`` around liquid (the paper's
    pre-training), as ``liquids_data::reader::FrameDataset``: item ``i`` is
    ``(input C x H x W, target H x W)``, its crop fixed by ``(seed, i)`` alone."""

    def __init__(self, sequences: Seq[Sequence], task="detection", crop: Optional[int] = None, seed: int = 0):
        super().__init__([(s, k) for s in sequences for k in s.frames], task, crop, seed)

    def __getitem__(self, i: int):
        if not 0 <= i < len(self.items):
            raise IndexError(i)
        s, k = self.items[i]
        x, y = s.sample(k, self.task)
        if self.crop is not None:
            o = crop_origin(y, self.crop, self._rng(i))
            if o is not None:
                x, y = crop_at(x, y, o[0], o[1], self.crop)
        return x, y


class _RunReader(_Reader):
    def __init__(self, items, length, task, crop, seed):
        super().__init__(items, task, crop, seed)
        self.length = length

    def __getitem__(self, i: int):
        if not 0 <= i < len(self.items):
            raise IndexError(i)
        s, a = self.items[i]
        frames = [s.sample(k, self.task) for k in range(a, a + self.length)]
        if self.crop is not None:
            o = crop_origin(frames[-1][1], self.crop, self._rng(i))
            if o is not None:
                frames = [crop_at(x, y, o[0], o[1], self.crop) for x, y in frames]
        return np.stack([x for x, _ in frames]), np.stack([y for _, y in frames])


class WindowReader(_RunReader):
    """Windows of the last ``window`` frames ending at every frame that has that many before
    it (the MF-CNN), as ``RunDataset::windows``: item ``i`` is ``(T x C x H x W, T x H x W)``,
    oldest first; with ``crop``, every frame is cut at one place near the last frame's liquid."""

    def __init__(self, sequences, window: int, task="detection", crop=None, seed=0):
        window = max(1, int(window))
        items = [(s, end + 1 - window) for s in sequences for end in range(s.frames.start + window - 1, s.frames.stop)]
        super().__init__(items, window, task, crop, seed)


class SequenceReader(_RunReader):
    """Runs of ``length`` frames from offsets ``stride`` apart (LSTM-CNN unrolls), as
    ``RunDataset::sequences`` (``liquids train`` uses ``stride = length``)."""

    def __init__(self, sequences, length: int, stride: Optional[int] = None, task="detection", crop=None, seed=0):
        length = max(1, int(length))
        stride = max(1, int(stride if stride is not None else length))
        items = [
            (s, a) for s in sequences for a in range(s.frames.start, max(s.frames.start, s.frames.stop - (length - 1)), stride)
        ]
        super().__init__(items, length, task, crop, seed)
