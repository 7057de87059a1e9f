"""A run's configuration, as ``liquids_nets::training::config::TrainConfig`` field for field
(the same ``config.json``), its checks, the learning-rate schedule, and the command line that
builds it (``liquids train``'s flags)."""

import argparse
import json
import math
from pathlib import Path
from typing import Dict

from ... import shipped
from ... import weights as wio
from ...augment import MAX_BLUR, MAX_COLOUR_JITTER, MAX_NOISE
from ...errors import LiquidsError

MODELS = ("cnn", "mfcnn", "lstm")
TASKS = ("detection", "tracking", "both")
SPLITS = ("e1", "e2", "e3", "e4")
SCHEDULES = ("constant", "cosine")
DEVICES = ("cpu", "cuda", "mps")
TRAINER = "trainer.json"
TORCH_STATE = "torch.pt"
#: The held-out subset scored with --eval-every (liquids_eval::evaluation::HELDOUT_*).
HELDOUT_SEQUENCES, HELDOUT_FRAMES = 2, 16


class TrainError(LiquidsError):
    """A flag or file that stops a run before it starts: the message names it."""

    def __init__(self, what: str):
        super().__init__(None, what)


# ---- the configuration: liquids_nets::training::config::TrainConfig, field for field -------


def paper_config(kind: str, task: str, dataset: str, split: str) -> Dict:
    """``TrainConfig::paper``: the paper's recipe for ``kind`` on ``task``."""
    tracking = task == "tracking"
    return {
        "net": {"kind": kind, "channels": 4 if tracking else 3, "layers": 3 if tracking else 5, "window": 32},
        "task": task,
        "dataset": str(dataset),
        "split": split,
        "crop": None,
        "init": None,
        "iterations": 61_000,
        "batch": {"cnn": 32, "mfcnn": 1, "lstm": 5}[kind],
        "unroll": 32 if task == "detection" else 160,
        "bptt": 32,
        "lr": 1e-4,
        "lr_schedule": "constant",
        "loss": {"positive": 1.0, "negative": 0.1},
        "augment": {"flip": False, "colour": 0.0},
        "seed": 0,
        "checkpoint_every": 500,
        "workers": 2,
    }


def written(cfg: Dict) -> Dict:
    """``cfg`` as ``liquids train`` writes ``config.json``: the fields at their default left
    out where serde leaves them out, so the Rust side reads it back (it refuses unknown
    fields)."""
    out = dict(cfg)
    for key, default in (("trunk_lr", 1.0), ("negative_repeat", 1), ("lstm_start", "random"), ("eval_every", None)):
        if out.get(key, default) == default:
            out.pop(key, None)
    aug = dict(out["augment"])
    for key in ("blur", "noise"):
        if aug.get(key, 0.0) == 0.0:
            aug.pop(key, None)
    out["augment"] = aug
    return out


def read_config(run) -> Dict:
    """The ``config.json`` of the run in ``run`` (ours or ``liquids train``'s)."""
    p = Path(run) / "config.json"
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise TrainError(f"{p}: no such file (not a training run)") from None
    except json.JSONDecodeError as e:
        raise TrainError(f"{p}: not JSON ({e})") from None


def lr_at(cfg: Dict, t: int) -> float:
    """The learning rate of iteration ``t`` (from 0), as ``TrainConfig::lr_at``."""
    if cfg.get("lr_schedule", "constant") == "cosine":
        x = t / max(cfg["iterations"], 1)
        return cfg["lr"] * 0.5 * (1.0 + math.cos(math.pi * x))
    return cfg["lr"]


def validate(cfg: Dict):
    """``TrainConfig::validate``: one error naming the field."""
    net = cfg["net"]
    wio.NetConfig(net["kind"], net["channels"], net["layers"], net["window"]).validate()
    want = 4 if cfg["task"] == "tracking" else 3
    if net["channels"] != want:
        raise TrainError(f"task {cfg['task']} takes {want} input channels, the network has {net['channels']}")
    for name in ("iterations", "batch", "unroll", "bptt", "checkpoint_every"):
        if int(cfg[name]) < 1:
            raise TrainError(f"--{name.replace('_', '-')} {cfg[name]}: must be at least 1")
    if int(cfg.get("negative_repeat", 1)) < 1:
        raise TrainError("--negative-repeat: must be at least 1")
    if cfg.get("eval_every") is not None and cfg["eval_every"] < 1:
        raise TrainError("--eval-every: must be at least 1")
    if not (math.isfinite(cfg["lr"]) and cfg["lr"] > 0):
        raise TrainError(f"--lr {cfg['lr']}: must be positive")
    if not 0.0 <= cfg.get("trunk_lr", 1.0) <= 1.0:
        raise TrainError(f"--trunk-lr {cfg['trunk_lr']}: must be in [0, 1] (a fraction of --lr)")
    if cfg.get("lstm_start", "random") != "random":
        raise TrainError("--lstm-start distil is liquids train's (no preset uses it); this trainer starts the LSTM at random")
    aug = cfg["augment"]
    for name, v, hi in (("--colour-jitter", aug.get("colour", 0.0), MAX_COLOUR_JITTER), ("--blur", aug.get("blur", 0.0), MAX_BLUR),
                        ("--noise", aug.get("noise", 0.0), MAX_NOISE)):
        if not (math.isfinite(v) and 0.0 <= v <= hi):
            raise TrainError(f"{name} {v}: must be in [0, {hi}]")
    w = cfg["loss"]
    if not (w["positive"] >= 0 and w["negative"] >= 0 and w["positive"] + w["negative"] > 0):
        raise TrainError(f"--loss-weights {w['positive']},{w['negative']}: two non-negative weights, not both 0")


# ---- the command line ----------------------------------------------------------------------


def _weights(s: str):
    parts = s.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"{s!r}: expected POSITIVE,NEGATIVE, e.g. 1.0,0.1")
    try:
        p, n = (float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: a weight must be a non-negative number") from None
    if not (p >= 0 and n >= 0 and math.isfinite(p) and math.isfinite(n)):
        raise argparse.ArgumentTypeError(f"{s!r}: a weight must be a non-negative number")
    if p + n == 0:
        raise argparse.ArgumentTypeError("the weights cannot both be 0")
    return {"positive": p, "negative": n}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m liquids.torch.train",
        description="Train a CNN, MF-CNN or LSTM-CNN on a liquids dataset split with PyTorch, on one process or "
        "many (torchrun), into a run directory liquids eval / predict / experiment read. Flags as liquids train's.",
    )
    a = p.add_argument
    a("--model", choices=MODELS, help="cnn, mfcnn or lstm (default cnn)")
    a("--task", choices=TASKS, help="detection (visible liquid from RGB), tracking (all liquid from the segmented map) or both")
    a("--dataset", help="the dataset directory")
    a("--split", choices=SPLITS, help="experiment whose training part is used (default e1)")
    a("--crops", action="store_true", default=None, help="train on 160x160 crops around liquid (pre-training)")
    a("--init", metavar="RUN_OR_CKPT", help="start from these weights: a run, a checkpoint directory, a .safetensors or a shipped name")
    a("--iterations", type=int, help="iterations (the paper: 61,000)")
    a("--batch", type=int, help="items per iteration, the global batch over all processes (paper: 32 CNN, 1 MF-CNN, 5 LSTM-CNN)")
    a("--window", type=int, help="MF-CNN window (32)")
    a("--unroll", type=int, help="LSTM unroll (32 detection, 160 tracking)")
    a("--bptt", type=int, help="truncated back-propagation chunk for the LSTM (32)")
    a("--lr", type=float, help="Adam learning rate (1e-4)")
    a("--lr-schedule", choices=SCHEDULES, help="constant (the paper's) or cosine (from --lr to 0 over the run)")
    a("--trunk-lr", type=float, metavar="F", help="the trunk's rate as a fraction of --lr in [0, 1] (0 freezes it)")
    a("--negative-repeat", type=int, metavar="N", help="each training sequence without liquid N times")
    a("--flip", action="store_true", default=None, help="mirror each training item left-right with probability 1/2")
    a("--colour-jitter", type=float, metavar="J", help="colour jitter in [0, 0.5] (RGB inputs)")
    a("--blur", type=float, metavar="PX", help="sensor blur: sigma drawn in [0, PX] per item (at most 3)")
    a("--noise", type=float, metavar="STD", help="sensor noise: std drawn in [0, STD] per item (at most 0.2)")
    a("--loss-weights", type=_weights, metavar="POS,NEG", help="loss weights of liquid and other pixels (1.0,0.1)")
    a("--seed", type=int, help="seed of the data order, crops, augmentation and (without --init) the weights (0)")
    a("--checkpoint-every", type=int, metavar="N", help="checkpoint every N iterations (500) and at the end")
    a("--eval-every", type=int, metavar="K", help="score a fixed held-out subset every K iterations (and at the end)")
    a("--eval-sequences", type=int, default=HELDOUT_SEQUENCES, metavar="N", help="test sequences in the held-out subset")
    a("--eval-frames", type=int, default=HELDOUT_FRAMES, metavar="N", help="frames of each held-out sequence")
    a("--workers", type=int, help="DataLoader worker processes per rank (2)")
    a("--device", choices=DEVICES, default="cpu", help="cpu, cuda (one GPU per rank: LOCAL_RANK) or mps")
    a("--amp", action="store_true", help="mixed precision: float16 on CUDA (with loss scaling), bfloat16 on the CPU")
    a("--like", metavar="RUN", help="start from this run's config.json (ours or liquids train's); flags override")
    a("--resume", metavar="RUN", help="continue this trainer's run from its latest checkpoint")
    a("--quiet", action="store_true", help="no progress lines")
    a("--out", help="the run directory")
    return p


_FLAG_FIELDS = {
    "iterations": "iterations", "batch": "batch", "unroll": "unroll", "bptt": "bptt", "lr": "lr",
    "lr_schedule": "lr_schedule", "trunk_lr": "trunk_lr", "negative_repeat": "negative_repeat", "seed": "seed",
    "checkpoint_every": "checkpoint_every", "eval_every": "eval_every", "workers": "workers", "init": "init",
}


def config_from(args) -> Dict:
    """The run's configuration: ``--like``'s (or the paper's), then every flag given."""
    if args.like:
        base = read_config(args.like)
        if args.task and args.task != base["task"]:
            tracking = args.task == "tracking"
            base["task"] = args.task
            base["net"].update(channels=4 if tracking else 3, layers=3 if tracking else 5)
        if args.model:
            base["net"]["kind"] = args.model
    else:
        if not args.dataset:
            raise TrainError("--dataset is required (or --like RUN, whose dataset is used)")
        base = paper_config(args.model or "cnn", args.task or "detection", args.dataset, args.split or "e1")
    cfg = json.loads(json.dumps(base))
    cfg.setdefault("augment", {"flip": False, "colour": 0.0})
    if args.dataset:
        cfg["dataset"] = args.dataset
    if args.split:
        cfg["split"] = args.split
    if args.crops:
        cfg["crop"] = 160
    for flag, field in _FLAG_FIELDS.items():
        v = getattr(args, flag)
        if v is not None:
            cfg[field] = v
    if args.window is not None:
        cfg["net"]["window"] = args.window
    if args.loss_weights is not None:
        cfg["loss"] = args.loss_weights
    if args.flip:
        cfg["augment"]["flip"] = True
    for flag, field in (("colour_jitter", "colour"), ("blur", "blur"), ("noise", "noise")):
        v = getattr(args, flag)
        if v is not None:
            cfg["augment"][field] = v
    if args.init and shipped.is_name(args.init):
        cfg["init"] = str(shipped.path(args.init))
    return cfg
