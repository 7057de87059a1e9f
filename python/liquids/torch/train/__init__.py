"""``python -m liquids.torch.train``: the paper's training recipe with our presets' choices, on
PyTorch, on one process or many (``torchrun``, Slurm), writing a run directory that ``liquids
eval --run``, ``liquids predict`` and ``liquids experiment`` read as they read ``liquids
train``'s.

    python -m liquids.torch.train --model cnn --task detection --dataset DATA --split e1 \\
        --iterations 3000 --batch 4 --lr 1e-3 --lr-schedule cosine --out RUN
    torchrun --nproc-per-node 4 -m liquids.torch.train --like RUN_OF_LIQUIDS_TRAIN --out RUN2
    python -m liquids.torch.train --resume RUN

What it shares with ``liquids train`` (``liquids_nets::training``), flag for flag:

- **the items**: the split's training sequences (negatives repeated ``--negative-repeat``
  times after them), as frames (CNN), windows (MF-CNN) or runs of ``--unroll`` frames
  (LSTM-CNN), crops around liquid with ``--crops``; the readers of :mod:`liquids.data`, which
  give the Rust readers' arrays for the same index and seed;
- **their order**: item ``p`` of the run (counted over iterations, ``--batch`` per iteration)
  is entry ``p mod n`` of epoch ``p // n``'s seeded permutation, so the order is a function of
  the seed alone and a resumed run reads what it would have;
- **the augmentation**: the mirror and colour jitter drawn per item from the seed and its
  position, bit for bit as Rust draws them (blur and noise to float rounding);
- **the step**: the weighted softmax loss (``--loss-weights``), Adam with PyTorch's constants,
  the learning rate at iteration ``t`` (constant or cosine), the trunk at ``--trunk-lr`` times
  the rate (0 freezes it), the LSTM-CNN's one-hot truth of frame 0 as its first fed-back output
  and its unroll trained in chunks of ``--bptt`` frames, one Adam step per chunk;
- **the run directory**: ``config.json`` (the same document ``liquids train`` writes, so
  ``--like`` reads either), ``metrics.jsonl`` (the same fields), ``init.json``,
  ``checkpoints/NNNNNNNN/weights.safetensors`` (our names and metadata) and ``state.json``,
  ``latest.json``. Added: ``trainer.json`` (this trainer, world size, device, precision,
  PyTorch's version) and each checkpoint's ``torch.pt`` (the weights and Adam's moments, for
  ``--resume``). A run of this trainer resumes here, one of ``liquids train`` in ``liquids
  train`` (the optimizer's records differ).

What differs: a run started without ``--init`` draws its weights from PyTorch's generator
(``torch.manual_seed(seed)`` and PyTorch's default initialisers), not from burn's, so it is
another draw of the same recipe; started from the same ``--init`` weights, the two trainers
take the same first step (``python/tests/test_train.py``).

**Data parallel** (``torchrun --nproc-per-node N``, or Slurm's ``srun``, see
``docs/slurm-train.sh``): ``--batch`` is the global batch, split into ``N`` equal parts (``N``
must divide it): rank ``r`` reads items ``r B/N .. (r+1) B/N - 1`` of each iteration through
:class:`RunSampler`. Each rank's loss is normalised by the weight sum of the whole global batch
(all-reduced), and the gradients are summed over ranks (one all-reduce of the flattened
gradients per step), so the step is the one-process step of the same global batch, up to float
rounding; the learning rate is the one-process rate (no scaling with ``N``). NCCL on CUDA,
gloo on the CPU. Only rank 0 writes. The same seed, world size, device and thread count give
the same bytes.
"""

from .loop import main, train

__all__ = ["main", "train"]
