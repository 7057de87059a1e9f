"""The Python slack precision/recall against `liquids eval --predictions`."""
import json

import numpy as np
import pytest
from PIL import Image

from liquids import Dataset, LiquidsError
from liquids import eval as ev

SLACKS = "0,1,2,2.5,4,8"


def _predictions(seq, out, rng):
    """Every file kind `liquids eval` reads: 8- and 16-bit PNGs, H x W and 1 x 1 x H x W
    probabilities, and 1 x 2 x H x W logits."""
    out.mkdir()
    for i, k in enumerate(seq.frames):
        t = np.roll(seq.labels(k).liquid, 2, axis=1).astype(np.float32)
        p = np.clip(0.7 * t + 0.4 * rng.random(t.shape), 0, 1).astype(np.float32)
        stem = f"{k:06d}"
        if i % 5 == 0:
            Image.fromarray((p * 255).round().astype(np.uint8)).save(out / f"{stem}.png")
        elif i % 5 == 1:
            Image.fromarray((p * 65535).round().astype(np.uint16)).save(out / f"{stem}.png")
        elif i % 5 == 2:
            np.save(out / f"{stem}.npy", p)
        elif i % 5 == 3:
            np.save(out / f"{stem}.npy", p[None, None])
        else:
            logit = (np.log(p + 1e-3) - np.log(1 - p + 1e-3)).astype(np.float32)
            np.save(out / f"{stem}.npy", np.stack([np.zeros_like(p), logit])[None])


@pytest.mark.parametrize("task", ["detection", "tracking"])
def test_pr_csv_and_summary_equal_liquids_evals(dataset_dir, run_liquids, tmp_path, task):
    ds = Dataset.open(dataset_dir)
    seq = next(s for s in ds.sequences if any(s.labels(k).visible.max() == 3 for k in s.frames))
    _predictions(seq, tmp_path / "pred", np.random.default_rng(0))
    labels = seq.dir / "labels"
    run_liquids("eval", "--predictions", tmp_path / "pred", "--labels", labels, "--task", task,
                "--slack", SLACKS, "--out", tmp_path / "rust")
    acc = ev.score_dirs(tmp_path / "pred", labels, task, [float(s) for s in SLACKS.split(",")])
    ev.write_report(acc, tmp_path / "py")
    assert (tmp_path / "py" / "pr.csv").read_text() == (tmp_path / "rust" / "pr.csv").read_text()
    want = json.loads((tmp_path / "rust" / "summary.json").read_text())
    assert json.loads((tmp_path / "py" / "summary.json").read_text()) == want
    assert acc.counts[2].truth > 0 and want["slacks"][2]["best_f1"] > 0.3


def test_network_predictions_score_as_liquid_eval_scores_them(dataset_dir, runs, run_liquids, tmp_path):
    seq = Dataset.open(dataset_dir).split("e2", "test")[-1]
    run_liquids("predict", "--checkpoint", runs["cnn"], "--input", seq.dir, "--npy", "--out", tmp_path / "p")
    for kind in ("png", "npy"):
        d = tmp_path / kind
        d.mkdir()
        for f in (tmp_path / "p").glob(f"*.{kind}"):
            f.rename(d / f.name)
        run_liquids("eval", "--predictions", d, "--labels", seq.dir / "labels", "--task", "both", "--out", tmp_path / f"r-{kind}")
        acc = ev.score_dirs(d, seq.dir / "labels", "both")
        assert ev.pr_csv(acc) == (tmp_path / f"r-{kind}" / "pr.csv").read_text()


def test_hand_made_masks_give_the_known_counts():
    truth = np.zeros((5, 10), dtype=bool)
    truth[2, 2:5] = True
    prob = np.zeros((5, 10), dtype=np.float32)
    prob[2, 2] = prob[2, 6] = prob[4, 2] = 0.9
    prob[2, 4] = 0.3
    acc = ev.Accumulator([0.0, 1.0, 2.0])
    acc.add(prob, truth)
    s0, s1, s2 = acc.counts
    assert (s0.predicted[50], s0.correct[50], s0.found[50], s0.truth) == (3, 1, 1, 3)
    assert (s1.correct[50], s1.found[50]) == (1, 2)
    assert (s2.correct[50], s2.found[50]) == (3, 3)
    assert (s0.predicted[30], s0.correct[30], s0.found[30]) == (4, 2, 2)
    assert ev.bins(np.array([0.0, 0.5, 0.499999, 1.0, 0.07, np.nan, -1, 2])).tolist() == [0, 50, 49, 100, 7, 0, 0, 100]


def test_a_missing_prediction_or_a_wrong_size_raises_naming_the_file(dataset_dir, tmp_path):
    seq = Dataset.open(dataset_dir).sequences[0]
    (tmp_path / "p").mkdir()
    with pytest.raises(LiquidsError, match=f"{seq.frames.start:06d}.png: no prediction for label"):
        ev.score_dirs(tmp_path / "p", seq.dir / "labels")
    for k in seq.frames:
        np.save(tmp_path / "p" / f"{k:06d}.npy", np.zeros((3, 3), dtype=np.float32))
    with pytest.raises(LiquidsError, match="prediction is 3x3, its label .* is 48x36"):
        ev.score_dirs(tmp_path / "p", seq.dir / "labels")
