"""Our checkpoints, ``weights.safetensors``: float32 tensors with the parameter names of the
networks (``trunk.convs.0.weight``, ``gates.bias``, ``up.deconv.weight``, ...) and our metadata
in the header's ``__metadata__`` (``liquids.kind``, ``liquids.channels``, ``liquids.layers``,
``liquids.window``, ``liquids.code_version``).

The safetensors format (an 8-byte header length, a JSON header, then the raw tensors) is read
and written here with numpy alone, so reading weights needs neither torch nor a compiled
package; the files are the ones the ``safetensors`` package reads and writes.
"""

import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Tuple

import numpy as np

from .errors import LiquidsError

FEATURES = 32
KINDS = ("cnn", "mfcnn", "lstm")
CODE_VERSION = "liquids-python 0.1.0"


def read(path) -> Tuple[Dict[str, np.ndarray], Dict[str, str]]:
    """``(tensors, metadata)`` of a safetensors file of float32 tensors. NaN or infinite values
    are refused, naming the tensor (a diverged run's weights)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise LiquidsError(path, f"cannot read ({e.strerror})") from None
    bad = lambda what: LiquidsError(path, f"not a safetensors file: {what}")
    if len(data) < 8:
        raise bad("too short")
    (n,) = struct.unpack("<Q", data[:8])
    if 8 + n > len(data):
        raise bad("the header runs past the end")
    try:
        header = json.loads(data[8 : 8 + n])
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise bad(f"header is not JSON ({e})") from None
    meta = {str(k): str(v) for k, v in (header.pop("__metadata__", None) or {}).items()}
    body = memoryview(data)[8 + n :]
    out = {}
    for name, t in header.items():
        if t.get("dtype") != "F32":
            raise LiquidsError(path, f"tensor {name} is {t.get('dtype')}, only float32 is supported")
        a, b = t["data_offsets"]
        shape = tuple(int(d) for d in t["shape"])
        if b > len(body) or b - a != 4 * int(np.prod(shape, dtype=np.int64)):
            raise bad(f"tensor {name}: offsets {a}..{b} do not fit shape {shape}")
        v = np.frombuffer(body[a:b], dtype="<f4").reshape(shape).copy()
        if not np.isfinite(v).all():
            i = int(np.flatnonzero(~np.isfinite(v.reshape(-1)))[0])
            raise LiquidsError(
                path, f"tensor {name} holds {v.reshape(-1)[i]} at flat index {i} (shape {list(shape)}); "
                "NaN and infinite weights are refused"
            )
        out[name] = v
    return out, meta


def write(path, tensors: Dict[str, np.ndarray], metadata: Optional[Dict[str, str]] = None):
    """Writes float32 tensors and metadata (names sorted, so the same weights give the same
    bytes), atomically (a temporary file renamed into place)."""
    path = Path(path)
    header = {"__metadata__": dict(sorted((metadata or {}).items()))}
    blobs, off = [], 0
    for name in sorted(tensors):
        v = np.ascontiguousarray(tensors[name], dtype="<f4")
        header[name] = {"dtype": "F32", "shape": list(v.shape), "data_offsets": [off, off + v.nbytes]}
        blobs.append(v.tobytes())
        off += v.nbytes
    head = json.dumps(header, separators=(",", ":")).encode()
    head += b" " * (-len(head) % 8)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        with open(tmp, "wb") as f:
            f.write(struct.pack("<Q", len(head)) + head)
            for b in blobs:
                f.write(b)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@dataclass(frozen=True)
class NetConfig:
    """What fixes a network's parameter tensors."""

    #: ``cnn``, ``mfcnn`` or ``lstm``.
    kind: str = "cnn"
    #: Input channels: 3 (RGB) or 4 (segmented one-hot).
    channels: int = 3
    #: Trunk layers: 5 (detection) or 3 (tracking).
    layers: int = 5
    #: Frames per MF-CNN window (32 in the paper; ignored by the others).
    window: int = 32

    def metadata(self) -> Dict[str, str]:
        return {
            "liquids.kind": self.kind,
            "liquids.channels": str(self.channels),
            "liquids.layers": str(self.layers),
            "liquids.window": str(self.window),
            "liquids.code_version": CODE_VERSION,
        }

    def validate(self, path=None):
        if self.kind not in KINDS:
            raise LiquidsError(path, f"network kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.channels not in (3, 4):
            raise LiquidsError(path, f"channels = {self.channels}: must be 3 (RGB) or 4 (segmented)")
        if not 1 <= self.layers <= 5:
            raise LiquidsError(path, f"layers = {self.layers}: must be 1..5 (5 detection, 3 tracking)")
        if self.window < 1:
            raise LiquidsError(path, f"window = {self.window}: must be at least 1")


def config_of(path, tensors: Dict[str, np.ndarray], meta: Dict[str, str], kind: Optional[str] = None) -> NetConfig:
    """The network a checkpoint holds: from our metadata or, for a file without it (such as
    ``torch_nets.py export`` writes), from the tensor shapes. ``kind``, when given, must agree:
    a file of another kind raises, saying which kind it holds."""

    def num(key):
        v = meta.get(key)
        if v is None:
            return None
        try:
            return int(v)
        except ValueError:
            raise LiquidsError(path, f"metadata {key} = {v!r} is not a number") from None

    held = meta.get("liquids.kind")
    if held is not None and held not in KINDS:
        raise LiquidsError(path, f"metadata liquids.kind = {held!r} is not one of {', '.join(KINDS)}")
    if held is None:
        if "gates.weight" in tensors:
            held = "lstm"
        elif "fc1.weight" in tensors and tensors["fc1.weight"].shape[1] > FEATURES:
            held = "mfcnn"
        elif "fc1.weight" in tensors:
            held = "cnn"
    if kind is not None and held is not None and kind != held:
        raise LiquidsError(path, f"holds a {held} network, not a {kind}")
    held = held or kind
    if held is None:
        raise LiquidsError(path, "neither our metadata nor the tensors say which network this is")
    layers = num("liquids.layers")
    if layers is None:
        layers = 0
        while f"trunk.convs.{layers}.weight" in tensors:
            layers += 1
    channels = num("liquids.channels")
    if channels is None:
        if "trunk.convs.0.weight" not in tensors:
            raise LiquidsError(path, "no trunk.convs.0.weight")
        channels = int(tensors["trunk.convs.0.weight"].shape[1])
    window = num("liquids.window")
    if window is None:
        window = tensors["fc1.weight"].shape[1] // FEATURES if held == "mfcnn" else 32
    cfg = NetConfig(held, channels, layers, window)
    cfg.validate(path)
    return cfg
