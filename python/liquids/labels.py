"""The label image convention, ``labels/NNNNNN.png``, as ``liquids_render::labels`` defines it.

8-bit RGBA per pixel: R the cup, G the bowl, B the liquid (255 where that object covers the
pixel centre, seen or hidden, else 0); A the visible object there: 0 background or table, 85 the
cup, 170 the bowl, 255 the liquid. Any other value is refused, naming the file.
"""

from pathlib import Path
from typing import NamedTuple, Optional, Tuple, Union

import numpy as np
from PIL import Image

from .errors import LiquidsError

ALPHA_NONE, ALPHA_CUP, ALPHA_BOWL, ALPHA_LIQUID = 0, 85, 170, 255
#: Visible-object classes, the channels of the segmented input.
NOTHING, CUP, BOWL, LIQUID = 0, 1, 2, 3
CONVENTION = "R, G, B in {0, 255}, A in {0, 85, 170, 255}"
#: The tracking input's size (width, height), the paper's 130x100.
TRACKING_SIZE = (130, 100)

_CLASS_OF_ALPHA = np.zeros(256, dtype=np.uint8)
_VALID_ALPHA = np.zeros(256, dtype=bool)
for _cls, _a in enumerate((ALPHA_NONE, ALPHA_CUP, ALPHA_BOWL, ALPHA_LIQUID)):
    _CLASS_OF_ALPHA[_a] = _cls
    _VALID_ALPHA[_a] = True


class Labels(NamedTuple):
    """One decoded label image, ``H x W`` each."""

    #: The cup covers the pixel (seen or not).
    cup: np.ndarray
    #: The bowl covers it.
    bowl: np.ndarray
    #: Liquid covers it (visible or hidden).
    liquid: np.ndarray
    #: What is seen there: 0 nothing (background, table), 1 cup, 2 bowl, 3 liquid (uint8).
    visible: np.ndarray


def read_image(path, mode: str, what: str) -> np.ndarray:
    """The array of an image that must be of PIL ``mode`` (``RGBA``, ``RGB``); anything else,
    or a file that does not decode, raises naming it (``what`` says what it should be)."""
    path = Path(path)
    try:
        with Image.open(path) as im:
            got = im.mode
            arr = np.asarray(im) if got == mode else None
    except (OSError, ValueError) as e:
        raise LiquidsError(path, f"not a readable image ({e})") from None
    if arr is None:
        raise LiquidsError(path, f"{what}, this image is {got}")
    return arr


def read_rgba(path) -> np.ndarray:
    """The ``H x W x 4`` uint8 array of an 8-bit RGBA PNG; anything else raises, naming it."""
    return read_image(path, "RGBA", "labels must be 8-bit RGBA")


def decode_labels(png: Union[str, Path, np.ndarray], name=None) -> Labels:
    """Decodes a label PNG (a path, or an ``H x W x 4`` uint8 array with ``name`` for
    messages), refusing values outside the convention as the Rust codec does."""
    if isinstance(png, np.ndarray):
        arr, where = png, name
        if arr.ndim != 3 or arr.shape[2] != 4 or arr.dtype != np.uint8:
            raise LiquidsError(where, f"labels must be H x W x 4 uint8, got {arr.shape} {arr.dtype}")
    else:
        arr, where = read_rgba(png), png
    rgb = arr[..., :3]
    bad = ((rgb != 0) & (rgb != 255)).any(axis=2) | ~_VALID_ALPHA[arr[..., 3]]
    if bad.any():
        y, x = np.argwhere(bad)[0]
        raise LiquidsError(
            where,
            f"label value {tuple(int(v) for v in arr[y, x])} at x={x}, y={y} is outside the "
            f"convention ({CONVENTION})",
        )
    return Labels(
        cup=arr[..., 0] == 255,
        bowl=arr[..., 1] == 255,
        liquid=arr[..., 2] == 255,
        visible=_CLASS_OF_ALPHA[arr[..., 3]],
    )


def nearest_indices(out: int, src: int) -> np.ndarray:
    """Source index of each of ``out`` samples resampled from ``src`` (nearest centre), as
    the Rust reader's ``nearest``."""
    i = np.arange(out, dtype=np.int64)
    return np.minimum(((2 * i + 1) * src) // (2 * out), src - 1)


def resize_nearest(a: np.ndarray, size: Optional[Tuple[int, int]]) -> np.ndarray:
    """``a`` (``H x W``, any dtype) resampled to ``size = (width, height)`` by nearest centre."""
    if size is None or (a.shape[1], a.shape[0]) == tuple(size):
        return a
    w, h = size
    return a[nearest_indices(h, a.shape[0])[:, None], nearest_indices(w, a.shape[1])[None, :]]


def detection_target(labels: Labels, size=None) -> np.ndarray:
    """Visible liquid (A = 255), ``H x W`` uint8 1/0, optionally resampled to ``size``."""
    return resize_nearest((labels.visible == LIQUID).astype(np.uint8), size)


def tracking_target(labels: Labels, size=None) -> np.ndarray:
    """All liquid, visible or hidden (B = 255), ``H x W`` uint8 1/0, optionally resampled to
    ``size`` (the tracking input's :data:`TRACKING_SIZE`)."""
    return resize_nearest(labels.liquid.astype(np.uint8), size)


def segmented_input(labels: Labels, size=TRACKING_SIZE) -> np.ndarray:
    """The tracking network's input: the visible object as a 4-channel one-hot
    (nothing, cup, bowl, liquid), ``4 x H x W`` float32 at ``size = (width, height)``."""
    v = resize_nearest(labels.visible, size)
    return (np.arange(4, dtype=np.uint8)[:, None, None] == v[None]).astype(np.float32)


def encode_labels(labels: Labels) -> np.ndarray:
    """The ``H x W x 4`` uint8 RGBA of decoded labels (the inverse of :func:`decode_labels`)."""
    on = lambda b: np.where(b, 255, 0).astype(np.uint8)
    alpha = np.array([ALPHA_NONE, ALPHA_CUP, ALPHA_BOWL, ALPHA_LIQUID], dtype=np.uint8)
    return np.stack([on(labels.cup), on(labels.bowl), on(labels.liquid), alpha[labels.visible]], axis=2)
