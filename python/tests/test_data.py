"""The readers against the Rust readers (`liquids dataset dump`), and bad datasets."""
import json
import shutil

import numpy as np
import pytest
from PIL import Image

from liquids import Dataset, FrameReader, LiquidsError, SequenceReader, WindowReader
from liquids._rng import ChaCha8, derive_seed

# (reader, split, part, task, crop, seed, length, stride): every reader, every task, crops
# on the liquid path and on the no-liquid path.
CASES = [
    ("frames", "e1", "train", "detection", 24, 7, 1, None),  # no visible liquid: random crops
    ("frames", "e2", "test", "detection", 20, 3, 1, None),  # crops near visible liquid
    ("frames", "e3", "train", "tracking", None, 0, 1, None),
    ("frames", "e4", "train", "both", 30, 11, 1, None),
    ("windows", "e3", "train", "tracking", 20, 5, 3, None),
    ("windows", "e2", "test", "detection", None, 0, 4, None),
    ("sequences", "e2", "test", "both", 24, 3, 4, 2),
    ("sequences", "e4", "train", "both", None, 0, 5, None),
]


def _reader(ds, kind, split, part, task, crop, seed, length, stride):
    seqs = ds.split(split, part)
    if kind == "frames":
        return FrameReader(seqs, task, crop, seed)
    if kind == "windows":
        return WindowReader(seqs, length, task, crop, seed)
    return SequenceReader(seqs, length, stride, task, crop, seed)


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(str(v) for v in c[:5]))
def test_readers_give_the_rust_readers_arrays_for_20_indices(dataset_dir, run_liquids, tmp_path, case):
    kind, split, part, task, crop, seed, length, stride = case
    args = ["dataset", "dump", dataset_dir, "--reader", kind, "--split", split, "--part", part, "--task", task,
            "--seed", seed, "--length", length, "--items", 20, "--out", tmp_path]
    if crop is not None:
        args += ["--crop", crop]
    if stride is not None:
        args += ["--stride", stride]
    run_liquids(*args)
    meta = json.loads((tmp_path / "items.json").read_text())
    r = _reader(Dataset.open(dataset_dir), *case)
    assert len(r) == meta["reader_items"] and meta["items"] == min(20, len(r)) > 0
    for i in range(meta["items"]):
        x, y = r[i]
        want_x = np.load(tmp_path / f"{i:06d}.input.npy")
        want_y = np.load(tmp_path / f"{i:06d}.target.npy")
        assert x.dtype == np.float32 and y.dtype == np.uint8
        assert x.shape == want_x.shape and np.array_equal(x, want_x), f"input of item {i}"
        assert np.array_equal(y.astype(np.float32), want_y), f"target of item {i}"


def test_the_crop_random_numbers_are_rand_chachas():
    # rand_chacha 0.9 ChaCha8Rng::seed_from_u64(42), first four next_u32 (from the Rust crate).
    r = ChaCha8.seed_from_u64(42)
    assert [r.next_u32() for _ in range(4)] == [962419617, 2928721845, 628724104, 4081401798]
    assert derive_seed(0, 0) != derive_seed(0, 1) and derive_seed(5, 3) == derive_seed(5, 3)


def test_the_splits_are_the_plans(dataset_dir):
    ds = Dataset.open(dataset_dir)
    info = json.loads((dataset_dir / "dataset.json").read_text())
    assert not ds.is_real and ds.test_sims == info["test_sims"]
    for e in ("e1", "e2", "e3", "e4"):
        for part in ("train", "test"):
            want = [s["id"] for s in info["sequences"] if s["splits"].get(e) == part]
            assert [s.id for s in ds.split(e, part)] == want
    # Whole simulations are held out.
    for s in ds.split("e1", "test"):
        assert s.sim in ds.test_sims
    assert all(s.sim not in ds.test_sims for s in ds.split("e1", "train"))
    s = ds.sequences[0]
    assert s.meta["format"] == "liquids-sequence/1" and s.rgb(s.frames.start).shape == (36, 48, 3)
    with pytest.raises(ValueError, match="unknown experiment"):
        ds.split("e5", "train")


def test_a_real_dataset_opens_with_its_recordings(tmp_path, dataset_dir):
    src = Dataset.open(dataset_dir).sequences[3]
    rec = tmp_path / "sequences" / "rec-a"
    for kind in ("rgb", "labels"):
        (rec / kind).mkdir(parents=True)
        for j, k in enumerate(src.frames[:3]):
            shutil.copy(src.frame_path(kind, k), rec / kind / f"{j:06d}.png")
    (tmp_path / "dataset.json").write_text(json.dumps({
        "format": "liquids-real/1", "code_version": "test", "labels_note": "",
        "recordings": [{"id": "rec-a", "frames": 3, "width": 48, "height": 36, "fps": 30.0, "liquid": True,
                        "splits": {"e1": "test"}}],
    }))
    ds = Dataset.open(tmp_path)
    assert ds.is_real and ds.test_sims == [] and [s.id for s in ds.split("e1", "test")] == ["rec-a"]
    x, y = FrameReader(ds.split("e1", "test"), "detection")[2]
    assert x.shape == (3, 36, 48) and np.array_equal(y, src.sample(src.frames[2], "detection")[1])


def test_an_unknown_format_version_raises_naming_dataset_json(tmp_path, dataset_dir):
    info = json.loads((dataset_dir / "dataset.json").read_text())
    info["format"] = "liquids-dataset/9"
    (tmp_path / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(LiquidsError, match=r"dataset\.json: format 'liquids-dataset/9' is not one"):
        Dataset.open(tmp_path)
    (tmp_path / "dataset.json").write_text("{not json")
    with pytest.raises(LiquidsError, match=r"dataset\.json: not JSON"):
        Dataset.open(tmp_path)
    with pytest.raises(LiquidsError, match="no dataset.json"):
        Dataset.open(tmp_path / "nowhere")


def test_a_missing_frame_or_a_bad_label_raises_naming_the_file(tmp_path, dataset_dir):
    shutil.copytree(dataset_dir, tmp_path / "d")
    ds = Dataset.open(tmp_path / "d")
    s = ds.split("e1", "train")[0]
    k = s.frames.start + 2
    s.frame_path("rgb", k).unlink()
    r = FrameReader([s], "detection")
    with pytest.raises(LiquidsError, match=f"rgb/{k:06d}.png: missing frame {k}"):
        r[2]
    a = np.asarray(Image.open(s.frame_path("labels", k + 1))).copy()
    a[0, 0] = [0, 0, 0, 99]
    Image.fromarray(a, "RGBA").save(s.frame_path("labels", k + 1))
    with pytest.raises(LiquidsError, match=f"labels/{k + 1:06d}.png: label value .* outside the convention"):
        r[3]
