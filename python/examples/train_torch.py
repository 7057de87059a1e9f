"""Fine-tune a liquids LSTM-CNN checkpoint in PyTorch on one of our datasets, and save weights
that `liquids predict` and `liquids eval --checkpoint` read back.

    python examples/train_torch.py --checkpoint RUN_OR_WEIGHTS --dataset DATASET \
        [--split e1] [--task detection] [--iterations 20] [--unroll 8] [--batch 2] \
        [--lr 1e-4] [--crop 160] [--seed 0] --out finetuned.safetensors

As `liquids train` does: Adam, the paper's 1.0 / 0.1 loss weights, the one-hot truth of each
run's first frame as the recurrent input of step 0. Then, for example:

    liquids predict --checkpoint finetuned.safetensors --input DATASET/sequences/ID --out pred
"""
import argparse
import time

import torch
from torch.utils.data import DataLoader

from liquids import Dataset
from liquids.torch import SequenceDataset, load, time_major, weighted_loss


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--checkpoint", required=True, help="a run directory, checkpoint directory or weights.safetensors")
    p.add_argument("--dataset", required=True)
    p.add_argument("--split", default="e1", choices=["e1", "e2", "e3", "e4"])
    p.add_argument("--task", default="detection", choices=["detection", "tracking", "both"])
    p.add_argument("--iterations", type=int, default=20)
    p.add_argument("--unroll", type=int, default=8, help="frames per training run")
    p.add_argument("--batch", type=int, default=2)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--crop", type=int, help="crop size around liquid (pixels); full frames without")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="the fine-tuned weights.safetensors")
    a = p.parse_args()

    torch.manual_seed(a.seed)
    net = load(a.checkpoint, kind="lstm")
    want = 4 if a.task == "tracking" else 3
    if net.config.channels != want:
        raise SystemExit(f"{a.checkpoint}: a {net.config.channels}-channel network, the {a.task} task gives {want}")
    ds = Dataset.open(a.dataset)
    train = SequenceDataset(ds.split(a.split, "train"), a.unroll, task=a.task, crop=a.crop, seed=a.seed)
    if len(train) == 0:
        raise SystemExit(f"{a.dataset}: no runs of {a.unroll} frames in the training part of {a.split}")
    g = torch.Generator().manual_seed(a.seed)
    loader = DataLoader(train, batch_size=a.batch, shuffle=True, collate_fn=time_major, generator=g, drop_last=False)
    opt = torch.optim.Adam(net.parameters(), lr=a.lr)
    net.train()
    it, t0 = 0, time.perf_counter()
    while it < a.iterations:
        for x, y in loader:
            first = torch.nn.functional.one_hot(y[0], 2).permute(0, 3, 1, 2).float()
            logits = net(x, first)
            t, n, _, h, w = logits.shape
            loss = weighted_loss(logits.reshape(t * n, 2, h, w), y.reshape(t * n, h, w))
            opt.zero_grad()
            loss.backward()
            opt.step()
            it += 1
            print(f"iteration {it}: loss {loss.item():.5f}")
            if it >= a.iterations:
                break
    net.eval()
    net.save(a.out)
    print(f"{it} iterations in {time.perf_counter() - t0:.1f} s; wrote {a.out}")


if __name__ == "__main__":
    main()
