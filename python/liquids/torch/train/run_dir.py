"""The run directory (``liquids_nets::run_dir::RunDir``'s layout, plus ``trainer.json`` and each
checkpoint's ``torch.pt``), the init chain (``training::init``) and the held-out subset
(``liquids_eval::evaluation::HeldOutSubset``)."""

import hashlib
import json
import os
from pathlib import Path
from typing import Dict, Optional, Tuple

import numpy as np
import torch

from ... import weights as wio
from ...data import Dataset
from ...errors import LiquidsError
from ...eval import Accumulator
from .. import models
from .config import TORCH_STATE, TrainError, read_config

@torch.no_grad()
def score_subset(net, cfg: Dict, ds: Dataset, part: str, sequences: int, frames: int, device) -> Tuple[float, Optional[float]]:
    """The weighted loss and best F1 at slack 2 on the first ``sequences`` sequences (id
    order) of the split's ``part``, ``frames`` frames from the middle of each, the network
    streaming from its zero state at the first."""
    seqs = sorted(ds.split(cfg["split"], part), key=lambda s: s.id)[:sequences]
    wp, wn = cfg["loss"]["positive"], cfg["loss"]["negative"]
    num = den = 0.0
    total = Accumulator([2.0])
    was = net.training
    net.eval()
    for s in seqs:
        n = len(s.frames)
        start = s.frames.start + (n - frames) // 2 if frames < n else s.frames.start
        ks = range(start, min(start + frames, s.frames.stop))
        xs, ts = zip(*[s.sample(k, cfg["task"]) for k in ks])
        logits = models.predict_sequence(net.cpu() if device.type != "cpu" else net, torch.from_numpy(np.stack(xs)))
        prob = models.probability(logits).numpy().astype(np.float32)
        for p, t in zip(prob, ts):
            truth = t == 1
            pt = np.where(truth, p, 1.0 - p).astype(np.float64)
            wt = np.where(truth, wp, wn)
            num -= float((wt * np.log(np.maximum(pt, 1e-12))).sum())
            den += float(wt.sum())
            total.add(p, truth)
    net.to(device)
    net.train(was)
    return num / max(den, 1e-12), total.counts[0].summary()["best_f1"]


# ---- the run directory ---------------------------------------------------------------------


def write_atomic(path: Path, text: str):
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    tmp.write_text(text)
    os.replace(tmp, path)


class Run:
    """The run directory (``liquids_nets::run_dir::RunDir``'s layout)."""

    def __init__(self, path):
        self.path = Path(path)

    def file(self, name: str) -> Path:
        return self.path / name

    def config(self) -> Dict:
        return read_config(self.path)

    def latest(self) -> Optional[Path]:
        try:
            name = json.loads(self.file("latest.json").read_text())["checkpoint"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError, TypeError):
            return None
        return self.path / name

    def save(self, net, opt, state: Dict, scaler=None):
        """Checkpoint ``NNNNNNNN`` whole (assembled beside, renamed), then ``latest.json``."""
        name = f"{state['iteration']:08d}"
        ckpts = self.file("checkpoints")
        ckpts.mkdir(parents=True, exist_ok=True)
        tmp, final = ckpts / f".{name}.partial", ckpts / name
        if tmp.exists():
            for f in tmp.iterdir():
                f.unlink()
        tmp.mkdir(exist_ok=True)
        models.save(net, tmp / "weights.safetensors")
        (tmp / "state.json").write_text(json.dumps(state, indent=2) + "\n")
        torch.save({"model": net.state_dict(), "optimizer": opt.state_dict(), "scaler": scaler.state_dict() if scaler else None},
                   tmp / TORCH_STATE)
        if final.exists():
            for f in final.iterdir():
                f.unlink()
            final.rmdir()
        os.replace(tmp, final)
        write_atomic(self.file("latest.json"), json.dumps({"checkpoint": f"checkpoints/{name}"}) + "\n")


def sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, lower-case hex (``InitRecord``'s)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def init_from(net, init: str, cfg: Dict) -> Tuple[Path, int]:
    """Loads every tensor of ``init`` (a run, a checkpoint, a weights file or a shipped name)
    whose name and shape fit ``net``, the MF-CNN's fusion from a CNN's first 1x1 layer on the
    last frame (zeros elsewhere); returns the file read and the tensors loaded."""
    try:
        file = models.checkpoint_file(init)
        tensors, meta = wio.read(file)
        held = wio.config_of(file, tensors, meta)
    except (LiquidsError, OSError) as e:
        raise TrainError(f"--init {init}: {e}") from None
    want = cfg["net"]
    if (held.channels, held.layers) != (want["channels"], want["layers"]):
        raise TrainError(
            f"--init {init}: a {held.kind} network of {held.channels} input channels and {held.layers} trunk layers "
            f"(trained for {'tracking' if held.channels == 4 else 'detection or both'}); the {cfg['task']} task's "
            f"{want['kind']} takes {want['channels']} channels and {want['layers']} layers"
        )
    have = net.state_dict()
    usable = {k: torch.from_numpy(v) for k, v in tensors.items() if k in have and tuple(have[k].shape) == v.shape}
    if want["kind"] == "mfcnn" and "fc1.weight" in tensors and tensors["fc1.weight"].shape[1] != have["fc1.weight"].shape[1]:
        cnn = tensors["fc1.weight"]
        out, tc = have["fc1.weight"].shape[:2]
        c = cnn.shape[1]
        if cnn.shape[0] == out and tc % c == 0:
            fused = torch.zeros_like(have["fc1.weight"])
            fused[:, tc - c :] = torch.from_numpy(cnn)
            usable["fc1.weight"] = fused
            if "fc1.bias" in tensors:
                usable["fc1.bias"] = torch.from_numpy(tensors["fc1.bias"])
    if not usable:
        raise TrainError(f"--init {init}: no tensor fits this network")
    have.update(usable)
    net.load_state_dict(have)
    return file, len(usable)
