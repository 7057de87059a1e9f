"""Read a liquids dataset with numpy and Pillow: its splits, one sequence's frames and labels,
and the arrays the training readers give.

    python examples/read_dataset.py DATASET [--out DIR]

With --out, writes DIR/frame.png (colour | visible liquid | all liquid) of the frame of the
first test sequence with the most visible liquid.
"""
import argparse
from pathlib import Path

import numpy as np
from PIL import Image

from liquids import Dataset, FrameReader, SequenceReader, decode_labels, segmented_input
from liquids.data import EXPERIMENTS


def main():
    p = argparse.ArgumentParser()
    p.add_argument("dataset")
    p.add_argument("--out")
    a = p.parse_args()

    ds = Dataset.open(a.dataset)
    print(ds)
    for e in EXPERIMENTS:
        train, test = ds.split(e, "train"), ds.split(e, "test")
        print(f"  {e}: {len(train)} training and {len(test)} test sequences")
    if not ds.is_real:
        print(f"  simulations held out for testing: {', '.join(ds.test_sims)}")

    seq = (ds.split("e1", "test") or ds.sequences)[0]
    k = max(seq.frames, key=lambda f: int((seq.labels(f).visible == 3).sum()))
    rgb = seq.rgb(k)
    labels = seq.labels(k)
    print(f"sequence {seq.id}: frames {seq.frames.start}..{seq.frames.stop}, {seq.size[0]}x{seq.size[1]}")
    print(f"  frame {k}: {int((labels.visible == 3).sum())} visible liquid pixels, "
          f"{int(labels.liquid.sum())} liquid pixels in all (hidden ones too)")
    print(f"  segmented input {segmented_input(labels).shape} (nothing, cup, bowl, liquid at 130x100)")
    if not ds.is_real:
        print(f"  rendered from {seq.meta['sim_id']} with view {seq.entry['view']}")

    frames = FrameReader(ds.split("e1", "train"), task="detection", crop=32, seed=0)
    x, y = frames[0]
    print(f"FrameReader (e1 train, 32x32 crops): {len(frames)} items; item 0 input {x.shape}, target {y.shape}")
    runs = SequenceReader(ds.split("e1", "train"), length=4, task="both")
    x, y = runs[0]
    print(f"SequenceReader (e1 train, 4 frames, all liquid): {len(runs)} items; item 0 input {x.shape}")

    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        mask = lambda m: np.repeat((m[..., None] * 255).astype(np.uint8), 3, axis=2)
        again = decode_labels(seq.frame_path("labels", k))
        panel = np.concatenate([rgb, mask(again.visible == 3), mask(again.liquid)], axis=1)
        Image.fromarray(panel).save(out / "frame.png")
        print(f"wrote {out / 'frame.png'}")


if __name__ == "__main__":
    main()
