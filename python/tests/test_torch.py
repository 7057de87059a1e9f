"""The PyTorch networks on our weights against `liquids predict --npy`, and PyTorch-saved
weights read back by `liquids predict`. Skipped, with the reason, without torch."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="PyTorch is not installed (pip install torch)")

from liquids import Dataset, LiquidsError, SequenceReader, FrameReader  # noqa: E402
from liquids.data import rgb_input  # noqa: E402
from liquids.torch import FrameDataset, SequenceDataset, load, predict_sequence, time_major  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _frames(seq):
    return torch.from_numpy(np.stack([rgb_input(seq.rgb(k)) for k in seq.frames]))


def _rust_logits(run_liquids, checkpoint, seq, out):
    run_liquids("predict", "--checkpoint", checkpoint, "--input", seq.dir, "--npy", "--out", out)
    return np.stack([np.load(out / f"{k:06d}.npy")[0] for k in seq.frames])


def _close(got, want):
    err = float(np.abs(got - want).max())
    scale = float(np.abs(want).max())
    assert err <= 1e-4 * scale, f"max |diff| {err:.3e} against max |logit| {scale:.3e}"


@pytest.mark.parametrize("model", ["cnn", "mfcnn", "lstm"])
def test_logits_on_our_weights_equal_liquid_predicts(dataset_dir, runs, run_liquids, tmp_path, model):
    seq = Dataset.open(dataset_dir).split("e2", "test")[-1]
    net = load(runs[model]).eval()
    assert net.config.kind == model and (model != "mfcnn" or net.config.window == 3)
    _close(predict_sequence(net, _frames(seq)).numpy(), _rust_logits(run_liquids, runs[model], seq, tmp_path))


def test_weights_fine_tuned_in_pytorch_load_in_liquids_predict(dataset_dir, runs, run_liquids, tmp_path):
    out = tmp_path / "finetuned.safetensors"
    r = subprocess.run(
        [str(a) for a in [sys.executable, EXAMPLES / "train_torch.py", "--checkpoint", runs["lstm"], "--dataset", dataset_dir,
         "--split", "e4", "--task", "both", "--iterations", 3, "--unroll", 3, "--lr", "1e-3", "--out", out]],
        capture_output=True, text=True,
    )
    assert r.returncode == 0, r.stderr
    before, after = load(runs["lstm"]), load(out)
    changed = [k for k, v in after.state_dict().items() if not torch.equal(v, before.state_dict()[k])]
    assert changed, "fine-tuning changed no weight"
    seq = Dataset.open(dataset_dir).split("e2", "test")[-1]
    _close(predict_sequence(after.eval(), _frames(seq)).numpy(), _rust_logits(run_liquids, out, seq, tmp_path / "p"))


def test_a_weights_file_of_another_kind_says_which_kind_it_holds(runs):
    with pytest.raises(LiquidsError, match="holds a cnn network, not a lstm"):
        load(runs["cnn"], kind="lstm")
    with pytest.raises(LiquidsError, match="holds a lstm network, not a mfcnn"):
        load(runs["lstm"], kind="mfcnn")


def test_torch_datasets_give_the_readers_arrays(dataset_dir):
    ds = Dataset.open(dataset_dir)
    seqs = ds.split("e2", "test")
    f, r = FrameDataset(seqs, "detection", crop=20, seed=3), FrameReader(seqs, "detection", 20, 3)
    x, y = f[5]
    assert x.dtype == torch.float32 and y.dtype == torch.int64
    assert np.array_equal(x.numpy(), r[5][0]) and np.array_equal(y.numpy(), r[5][1])
    s = SequenceDataset(seqs, 4, task="both")
    xb, yb = time_major([s[0], s[1]])
    assert xb.shape == (4, 2, 3, 36, 48) and yb.shape == (4, 2, 36, 48)
    assert np.array_equal(xb[:, 1].numpy(), SequenceReader(seqs, 4, task="both")[1][0])
