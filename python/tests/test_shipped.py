"""The shipped networks from Python: the same eight the binary builds in, loaded by name."""
import hashlib
import json

import numpy as np
import pytest

from liquids import LiquidsError, shipped

torch = pytest.importorskip("torch", reason="PyTorch is not installed")

from liquids import Dataset  # noqa: E402
from liquids.data import rgb_input  # noqa: E402
from liquids.torch import load, predict_sequence  # noqa: E402

STANDARD = ["e1-cnn", "e1-mfcnn", "e1-lstm", "e2-lstm", "e3-cnn", "e3-mfcnn", "e3-lstm", "e4-lstm"]


def test_the_package_installs_the_eight_networks_the_binary_lists(run_liquids):
    assert shipped.names() == STANDARD
    assert json.loads(run_liquids("models", "--json")) == shipped.index()


def test_every_shipped_weights_file_is_the_one_its_index_names():
    for m in shipped.index()["models"]:
        data = (shipped.models_dir() / m["weights"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == m["sha256"], m["name"]
        assert m["results"]["best_f1"] is not None and m["results"]["test_sequences"] > 0


def test_an_unknown_name_lists_the_shipped_names():
    with pytest.raises(LiquidsError, match="e1-lsmt: not a shipped network.*e1-cnn, e1-mfcnn"):
        load("e1-lsmt")


@pytest.mark.parametrize("name", [n for n in STANDARD if not n.startswith("e3")])
def test_a_shipped_network_by_name_gives_the_logits_liquids_predict_gives(name, dataset_dir, run_liquids, tmp_path):
    net = load(name).eval()
    m = shipped.entry(name)
    assert net.config.kind == m["kind"]
    seq = Dataset.open(dataset_dir).split("e2", "test")[-1]
    frames = torch.from_numpy(np.stack([rgb_input(seq.rgb(k)) for k in seq.frames]))
    got = predict_sequence(net, frames).numpy()
    run_liquids("predict", "--checkpoint", name, "--input", seq.dir, "--npy", "--out", tmp_path)
    want = np.stack([np.load(tmp_path / f"{k:06d}.npy")[0] for k in seq.frames])
    err, scale = float(np.abs(got - want).max()), float(np.abs(want).max())
    assert err <= 1e-4 * scale, f"{name}: max |diff| {err:.3e} against max |logit| {scale:.3e}"


@pytest.mark.parametrize("name", ["e3-cnn", "e3-mfcnn", "e3-lstm"])
def test_the_tracking_networks_read_the_segmented_map(name):
    net = load(name)
    assert net.config.channels == 4 and net.config.kind == shipped.entry(name)["kind"]
    cfg = json.loads((shipped.path(name) / "config.json").read_text())
    assert cfg["task"] == "tracking" == shipped.entry(name)["task"]
