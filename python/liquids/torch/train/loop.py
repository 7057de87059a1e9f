"""The training loop (``training::train_observed``) and ``main``."""

import json
import math
import os
import sys
import time
from typing import Dict

import torch

from ... import weights as wio
from ...data import Dataset
from ...errors import LiquidsError
from .. import models
from .config import TORCH_STATE, TRAINER, TrainError, config_from, lr_at, parser, validate, written
from .items import Items, RunSampler, collate, reader_for
from .run_dir import Run, init_from, score_subset, sha256, write_atomic
from .step import Stepper, World, make_optimizer

class Progress:
    def __init__(self, total: int, quiet: bool):
        self.total, self.quiet, self.last = total, quiet, 0.0

    def __call__(self, m: Dict, first: int):
        if self.quiet:
            return
        now = time.monotonic()
        if now - self.last < 2.0 and m["iteration"] != self.total and "heldout_loss" not in m:
            return
        self.last = now
        rate = m["its_per_s"]
        eta = (self.total - m["iteration"]) / rate if rate > 0 else float("inf")
        held = ""
        if "heldout_loss" in m:
            f1 = m.get("heldout_f1")
            held = f"  held-out loss {m['heldout_loss']:.4f}, F1 {'undefined' if f1 is None else f'{f1:.3f}'}"
        print(f"train {m['iteration']}/{self.total}  loss {m['loss']:.4f}{held}  {rate:.2f} it/s  ETA {eta:.0f} s",
              file=sys.stderr, flush=True)


def train(args) -> Dict:
    """Runs the training the arguments ask for; returns the final state (rank 0's view)."""
    resume = args.resume is not None
    run = Run(args.resume if resume else (args.out or ""))
    if not resume and not args.out:
        raise TrainError("--out RUN_DIR (or --resume RUN_DIR) is required")
    if resume:
        cfg = run.config()
        if args.iterations is not None:
            cfg["iterations"] = args.iterations
        trainer = json.loads(run.file(TRAINER).read_text()) if run.file(TRAINER).is_file() else None
        if trainer is None:
            raise TrainError(f"--resume {run.path}: not a run of this trainer (no {TRAINER}); resume it with liquids train --resume")
    else:
        cfg = config_from(args)
        if run.file("config.json").exists():
            raise TrainError(f"--out {run.path}: already holds a run; use --resume to continue it, or another --out")
    validate(cfg)
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if cfg["batch"] % size:
        raise TrainError(f"--batch {cfg['batch']}: the global batch must divide into the {size} processes (WORLD_SIZE)")
    world = World(args.device)
    try:
        ds = Dataset.open(cfg["dataset"])
    except LiquidsError as e:
        raise TrainError(f"--dataset: {e}") from None
    reader = reader_for(cfg, ds)
    if cfg.get("eval_every") is not None and not ds.split(cfg["split"], "test"):
        raise TrainError(f"--eval-every: split {cfg['split']} of {cfg['dataset']} has no test sequences to score")

    state = {"iteration": 0, "items": 0, "loss": float("nan")}
    init_record = None
    if resume:
        net = models.build(wio.NetConfig(**cfg["net"]))
        ckpt = run.latest()
        if ckpt is None or not (ckpt / TORCH_STATE).is_file():
            raise TrainError(f"--resume {run.path}: no complete checkpoint of this trainer to continue from")
        saved = torch.load(ckpt / TORCH_STATE, map_location="cpu", weights_only=True)
        net.load_state_dict(saved["model"])
        state = json.loads((ckpt / "state.json").read_text())
    else:
        torch.manual_seed(cfg["seed"])
        net = models.build(wio.NetConfig(**cfg["net"]))
        if cfg.get("init"):
            file, _ = init_from(net, cfg["init"], cfg)
            init_record = {"weights": str(file), "sha256": sha256(file)}
    net.to(world.device).train()
    opt = make_optimizer(net, cfg)
    stepper = Stepper(net, opt, cfg, world, args.amp)
    if resume:
        opt.load_state_dict(saved["optimizer"])
        if stepper.scaler is not None and saved.get("scaler"):
            stepper.scaler.load_state_dict(saved["scaler"])

    metrics_path = run.file("metrics.jsonl")
    if world.writer:
        run.path.mkdir(parents=True, exist_ok=True)
        (run.path / "checkpoints").mkdir(exist_ok=True)
        if not resume:
            write_atomic(run.file("config.json"), json.dumps(written(cfg), indent=2) + "\n")
            if init_record:
                write_atomic(run.file("init.json"), json.dumps(init_record, indent=2) + "\n")
        write_atomic(run.file(TRAINER), json.dumps({
            "trainer": "liquids.torch.train", "world_size": world.size, "device": world.device.type,
            "amp": bool(args.amp), "torch": torch.__version__, "threads": torch.get_num_threads(),
        }, indent=2) + "\n")
        kept = []
        if metrics_path.is_file():
            for line in metrics_path.read_text().splitlines():
                try:
                    if json.loads(line)["iteration"] <= state["iteration"]:
                        kept.append(line)
                except (json.JSONDecodeError, KeyError):
                    pass
        log = open(metrics_path, "w")
        for line in kept:
            log.write(line + "\n")
    world.barrier()

    first = state["iteration"]
    sampler = RunSampler(len(reader), cfg, state["items"], first, world.rank, world.size)
    loader = torch.utils.data.DataLoader(
        Items(reader, cfg), batch_size=cfg["batch"] // world.size, sampler=sampler, num_workers=int(cfg.get("workers", 2)),
        collate_fn=collate, prefetch_factor=2 if int(cfg.get("workers", 2)) > 0 else None, persistent_workers=False,
    )
    progress = Progress(cfg["iterations"], args.quiet or not world.writer)
    started = time.monotonic()
    for x, y in loader:
        lr = lr_at(cfg, state["iteration"])
        loss = stepper(x, y, lr)
        if not math.isfinite(loss):
            latest = run.latest()
            raise TrainError(f"loss is {loss} at iteration {state['iteration'] + 1}; stopped, the last good checkpoint is "
                             f"{latest if latest else 'none'}")
        state = {"iteration": state["iteration"] + 1, "items": state["items"] + cfg["batch"], "loss": loss}
        secs = time.monotonic() - started
        m = {"iteration": state["iteration"], "loss": loss, "its_per_s": (state["iteration"] - first) / max(secs, 1e-9),
             "seconds": secs}
        k = cfg.get("eval_every")
        if k and (state["iteration"] % k == 0 or state["iteration"] == cfg["iterations"]) and world.writer:
            hl, hf = score_subset(net, cfg, ds, "test", args.eval_sequences, args.eval_frames, world.device)
            tl, tf = score_subset(net, cfg, ds, "train", args.eval_sequences, args.eval_frames, world.device)
            m.update({"heldout_loss": hl, "train_subset_loss": tl})
            if hf is not None:
                m["heldout_f1"] = hf
            if tf is not None:
                m["train_subset_f1"] = tf
        if world.writer:
            log.write(json.dumps(m) + "\n")
            progress(m, first)
            if state["iteration"] % cfg["checkpoint_every"] == 0 or state["iteration"] == cfg["iterations"]:
                log.flush()
                run.save(net, opt, state, stepper.scaler)
        if state["iteration"] % cfg["checkpoint_every"] == 0:
            world.barrier()
    if world.writer:
        log.close()
    world.barrier()
    world.close()
    return state


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        state = train(args)
    except TrainError as e:
        print(f"error: {e.what}", file=sys.stderr)
        return 1
    except LiquidsError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if int(os.environ.get("RANK", "0")) == 0:
        out = args.resume or args.out
        print(f"{out}: {state['iteration']} iterations, last loss {state['loss']:.5f}; latest checkpoint "
              f"{Run(out).latest()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
