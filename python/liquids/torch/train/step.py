"""One iteration (``training::step``) on this rank's share of the global batch, and the
distributed context it runs in."""

import os
from typing import Dict

import torch
import torch.nn.functional as F

from .config import TrainError

class World:
    """This process's rank among ``size`` (1 without ``torchrun``) and its device."""

    def __init__(self, device: str):
        self.size = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        local = int(os.environ.get("LOCAL_RANK", "0"))
        if device == "cuda":
            if not torch.cuda.is_available():
                raise TrainError("--device cuda: PyTorch sees no CUDA GPU here (torch.cuda.is_available() is False)")
            self.device = torch.device("cuda", local % torch.cuda.device_count())
            torch.cuda.set_device(self.device)
        elif device == "mps":
            if not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
                raise TrainError("--device mps: PyTorch sees no Metal device here")
            self.device = torch.device("mps")
        else:
            self.device = torch.device("cpu")
        self.distributed = self.size > 1
        if self.distributed and not torch.distributed.is_initialized():
            backend = "nccl" if self.device.type == "cuda" else "gloo"
            torch.distributed.init_process_group(backend=backend)

    @property
    def writer(self) -> bool:
        return self.rank == 0

    def sum_(self, t: torch.Tensor) -> torch.Tensor:
        """``t`` summed over ranks, in place."""
        if self.distributed:
            torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.SUM)
        return t

    def barrier(self):
        if self.distributed:
            torch.distributed.barrier()

    def close(self):
        if self.distributed and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


# ---- the step ------------------------------------------------------------------------------


def _terms(logits, target, w):
    """The weighted loss's numerator and weight sum over a batch: ``-sum w_y log p_y`` and
    ``sum w_y`` (``liquids_nets::loss::weighted_loss`` is their ratio)."""
    cw = torch.tensor([w["negative"], w["positive"]], dtype=torch.float32, device=logits.device)
    wt = cw[target]
    nll = -F.log_softmax(logits.float(), 1).gather(1, target[:, None]).squeeze(1)
    return (wt * nll).sum(), wt.sum()


def _trunk_params(net):
    return list(net.trunk.parameters())


def _head_params(net):
    trunk = {id(p) for p in net.trunk.parameters()}
    return [p for p in net.parameters() if id(p) not in trunk]


def make_optimizer(net, cfg: Dict):
    """Adam with PyTorch's defaults: the trunk at ``trunk_lr`` times the rate (frozen at 0)."""
    tl = cfg.get("trunk_lr", 1.0)
    if tl == 0.0:
        for p in _trunk_params(net):
            p.requires_grad_(False)
        groups = [{"params": _head_params(net), "scale": 1.0}]
    elif tl == 1.0:
        groups = [{"params": list(net.parameters()), "scale": 1.0}]
    else:
        groups = [{"params": _trunk_params(net), "scale": tl}, {"params": _head_params(net), "scale": 1.0}]
    return torch.optim.Adam(groups, lr=cfg["lr"], betas=(0.9, 0.999), eps=1e-8)


def _set_lr(opt, lr: float):
    for g in opt.param_groups:
        g["lr"] = lr * g["scale"]


def _sync_grads(world: World, params):
    """Sums the gradients over ranks: one all-reduce of them flattened."""
    if not world.distributed:
        return
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    world.sum_(flat)
    k = 0
    for g in grads:
        g.copy_(flat[k : k + g.numel()].view_as(g))
        k += g.numel()


class Stepper:
    """One iteration of ``training::step::step`` on this rank's share of the global batch."""

    def __init__(self, net, opt, cfg: Dict, world: World, amp: bool):
        self.net, self.opt, self.cfg, self.world = net, opt, cfg, world
        self.params = [p for g in opt.param_groups for p in g["params"]]
        dev = world.device.type
        self.amp = amp
        self.autocast_dtype = torch.float16 if dev == "cuda" else torch.bfloat16
        self.scaler = torch.amp.GradScaler("cuda") if amp and dev == "cuda" else None

    def _autocast(self):
        return torch.autocast(self.world.device.type, dtype=self.autocast_dtype, enabled=self.amp)

    def _backward_step(self, loss):
        self.opt.zero_grad(set_to_none=True)
        if self.scaler is not None:
            self.scaler.scale(loss).backward()
            self.scaler.unscale_(self.opt)
            _sync_grads(self.world, self.params)
            self.scaler.step(self.opt)
            self.scaler.update()
        else:
            loss.backward()
            _sync_grads(self.world, self.params)
            self.opt.step()

    def _global(self, pairs):
        """Per-term global losses from local ``(num, den)`` pairs: each local numerator over
        its term's weight sum across ranks; returns the local loss to differentiate and the
        global loss's value."""
        nums = torch.stack([n for n, _ in pairs])
        dens = self.world.sum_(torch.stack([d for _, d in pairs]).detach().clone())
        local = (nums / dens).mean()
        value = self.world.sum_(nums.detach().clone()) / dens
        return local, float(value.mean())

    def __call__(self, x, y, lr: float) -> float:
        _set_lr(self.opt, lr)
        net, w = self.net, self.cfg["loss"]
        kind = self.cfg["net"]["kind"]
        x, y = x.to(self.world.device), y.to(self.world.device)
        if kind == "cnn":
            with self._autocast():
                logits = net(x[:, 0])
            local, value = self._global([_terms(logits, y[:, 0], w)])
            self._backward_step(local)
            return value
        if kind == "mfcnn":
            with self._autocast():
                logits = net(x)
            local, value = self._global([_terms(logits, y[:, -1], w)])
            self._backward_step(local)
            return value
        # LSTM-CNN: time-major, the truth of frame 0 as the first fed-back output, truncated
        # back-propagation in chunks of bptt frames, one Adam step per chunk.
        n, t_len, _, h, wd = x.shape
        xs, ys = x.transpose(0, 1), y.transpose(0, 1)
        state = None
        total, chunks = 0.0, 0
        for t0 in range(0, t_len, self.cfg["bptt"]):
            t1 = min(t0 + self.cfg["bptt"], t_len)
            pairs = []
            with self._autocast():
                for t in range(t0, t1):
                    feats = net.trunk(xs[t])
                    if state is None:
                        cell, hidden, _ = net.zero_state(n, h, wd, feats.shape[2:], x.device)
                        first = F.one_hot(ys[0], 2).permute(0, 3, 1, 2).float()
                        state = (cell, hidden, first)
                    logits, state = net.step_features(feats, state, h, wd)
                    pairs.append(_terms(logits, ys[t], w))
            local, value = self._global(pairs)
            self._backward_step(local)
            total += value
            chunks += 1
            state = tuple(s.detach() for s in state)
        return total / chunks
