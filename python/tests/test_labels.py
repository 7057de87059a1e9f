"""The label decoder against the label PNGs the Rust renderer wrote."""
import json

import numpy as np
import pytest
from PIL import Image

from liquids import Dataset, LiquidsError, decode_labels, detection_target, segmented_input, tracking_target
from liquids import labels as lab


def test_every_rendered_label_decodes_consistently_and_counts_as_the_rust_stats(dataset_dir, run_liquids):
    ds = Dataset.open(dataset_dir)
    vis = all_ = px = 0
    for s in ds.sequences:
        for k in s.frames:
            l = s.labels(k)
            # The visible object is always marked present in its own channel.
            assert not ((l.visible == lab.CUP) & ~l.cup).any()
            assert not ((l.visible == lab.BOWL) & ~l.bowl).any()
            assert not ((l.visible == lab.LIQUID) & ~l.liquid).any()
            raw = np.asarray(Image.open(s.frame_path("labels", k)))
            assert np.array_equal(lab.encode_labels(l), raw)
            vis += int((l.visible == lab.LIQUID).sum())
            all_ += int(l.liquid.sum())
            px += l.visible.size
    st = json.loads(run_liquids("dataset", "stats", dataset_dir, "--json"))
    assert st["frames"] == sum(len(s.frames) for s in ds.sequences)
    assert vis / px == st["visible_liquid_fraction"]
    assert all_ / px == st["all_liquid_fraction"]
    assert all_ > vis > 0, "the fixture has visible and hidden liquid"


def test_targets_and_segmented_input_follow_the_convention():
    a = np.array([[[0, 255, 255, 170], [0, 0, 255, 255], [255, 0, 0, 85], [0, 0, 0, 0]]], dtype=np.uint8)
    l = decode_labels(a, name="hand-made")
    assert detection_target(l).tolist() == [[0, 1, 0, 0]]
    assert tracking_target(l).tolist() == [[1, 1, 0, 0]]
    seg = segmented_input(l, size=(4, 1))
    assert seg.shape == (4, 1, 4) and seg.dtype == np.float32
    assert seg[:, 0, :].argmax(axis=0).tolist() == [2, 3, 1, 0]
    assert seg.sum(axis=0).tolist() == [[1, 1, 1, 1]]
    # Nearest-centre resampling, as the Rust reader's.
    assert lab.nearest_indices(4, 8).tolist() == [1, 3, 5, 7]
    assert lab.nearest_indices(100, 300)[99] == 298


@pytest.mark.parametrize("bad", [[1, 0, 0, 0], [0, 128, 0, 0], [0, 0, 254, 0], [0, 0, 0, 86]])
def test_a_label_value_outside_the_convention_raises_naming_the_file(tmp_path, bad):
    a = np.zeros((3, 5, 4), dtype=np.uint8)
    a[1, 2] = bad
    p = tmp_path / "000007.png"
    Image.fromarray(a, "RGBA").save(p)
    with pytest.raises(LiquidsError) as e:
        decode_labels(p)
    assert "000007.png" in str(e.value) and "outside the convention" in str(e.value)
    assert "x=2, y=1" in str(e.value)


def test_labels_that_are_not_rgba_raise_naming_the_file(tmp_path):
    p = tmp_path / "grey.png"
    Image.fromarray(np.zeros((4, 4), dtype=np.uint8)).save(p)
    with pytest.raises(LiquidsError, match="grey.png.*8-bit RGBA"):
        decode_labels(p)
