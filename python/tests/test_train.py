"""``python -m liquids.torch.train`` against ``liquids train``: the same first step from the same
weights, the same loss curve on 2 gloo processes as on 1, exact resume after kill -9, a run
directory the binary reads, and one clear error for bad input."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="PyTorch is not installed")

from liquids import Dataset  # noqa: E402
from liquids.data import rgb_input  # noqa: E402
from liquids.torch import load, predict_sequence  # noqa: E402

# One thread per process, so runs compare byte for byte and two processes share 2 cores.
ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


def trainer(*args, env=None, check=True):
    r = subprocess.run([sys.executable, "-m", "liquids.torch.train", "--quiet", *map(str, args)],
                       capture_output=True, text=True, env=env or ENV)
    if check and r.returncode != 0:
        raise AssertionError(f"trainer {' '.join(map(str, args))} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
    return r


def torchrun(n, *args):
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(n),
                        "-m", "liquids.torch.train", "--quiet", *map(str, args)], capture_output=True, text=True, env=ENV)
    assert r.returncode == 0, f"torchrun failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"


def losses(run):
    return [json.loads(line)["loss"] for line in (run / "metrics.jsonl").read_text().splitlines()]


def scores(run, key):
    return [json.loads(line).get(key) for line in (run / "metrics.jsonl").read_text().splitlines()]


def close(a, b, rel=1e-5):
    assert len(a) == len(b), (a, b)
    for x, y in zip(a, b):
        assert abs(x - y) <= rel * abs(y), f"{a} against {b}"


RECIPES = {
    # the CNN with the mirror and the colour jitter from the CNN's weights
    "cnn": ["--model", "cnn", "--task", "detection", "--split", "e1", "--batch", 2, "--flip", "--colour-jitter", 0.2],
    # the MF-CNN on a cosine schedule with its trunk at half the rate, from the MF-CNN's
    "mfcnn": ["--model", "mfcnn", "--window", 3, "--task", "detection", "--split", "e1", "--batch", 2,
              "--lr-schedule", "cosine", "--trunk-lr", 0.5],
    # the LSTM-CNN from RGB to all liquid, unrolled 6 frames in chunks of 3, mirrored
    "lstm": ["--model", "lstm", "--window", 3, "--task", "both", "--split", "e4", "--batch", 2, "--unroll", 6, "--bptt", 3,
             "--flip"],
}


@pytest.mark.parametrize("model", ["cnn", "mfcnn", "lstm"])
def test_the_first_step_from_the_same_weights_is_liquid_trains(model, dataset_dir, runs, run_liquids, tmp_path):
    recipe = RECIPES[model] + ["--dataset", dataset_dir, "--iterations", 2, "--lr", 1e-3, "--init", runs[model],
                               "--eval-every", 1]
    run_liquids("train", *recipe, "--eval-frames", 6, "--out", tmp_path / "rust")
    # --like repeats the Rust run's recipe from its config.json.
    trainer("--like", tmp_path / "rust", "--workers", 0, "--eval-frames", 6, "--out", tmp_path / "torch")
    rust, ours = losses(tmp_path / "rust"), losses(tmp_path / "torch")
    close(ours[:1], rust[:1], 1e-5)
    close(ours, rust, 1e-3)
    # The held-out subset is scored as liquid train scores it.
    for key in ("heldout_loss", "train_subset_loss"):
        close(scores(tmp_path / "torch", key)[:1], scores(tmp_path / "rust", key)[:1], 1e-5)
    assert scores(tmp_path / "torch", "train_subset_f1")[:1] == pytest.approx(scores(tmp_path / "rust", "train_subset_f1")[:1])
    a = json.loads((tmp_path / "rust" / "config.json").read_text())
    b = json.loads((tmp_path / "torch" / "config.json").read_text())
    a.pop("workers"), b.pop("workers")
    assert a == b
    init = json.loads((tmp_path / "torch" / "init.json").read_text())
    assert init["sha256"] == json.loads((tmp_path / "rust" / "init.json").read_text())["sha256"]


def test_two_gloo_processes_give_the_one_process_loss_curve_and_weights_liquids_predict_reads(
        dataset_dir, runs, run_liquids, tmp_path):
    recipe = RECIPES["lstm"] + ["--dataset", dataset_dir, "--iterations", 4, "--lr", 1e-3, "--init", runs["lstm"],
                                "--checkpoint-every", 2, "--workers", 0]
    trainer(*recipe, "--out", tmp_path / "one")
    torchrun(2, *recipe, "--out", tmp_path / "two")
    close(losses(tmp_path / "two"), losses(tmp_path / "one"), 1e-5)
    assert json.loads((tmp_path / "two" / "trainer.json").read_text())["world_size"] == 2
    # The weights load in liquids predict and give the logits PyTorch gives.
    net = load(tmp_path / "two").eval()
    seq = Dataset.open(dataset_dir).split("e2", "test")[-1]
    frames = torch.from_numpy(np.stack([rgb_input(seq.rgb(k)) for k in seq.frames]))
    got = predict_sequence(net, frames).numpy()
    run_liquids("predict", "--checkpoint", tmp_path / "two", "--input", seq.dir, "--npy", "--out", tmp_path / "p")
    want = np.stack([np.load(tmp_path / "p" / f"{k:06d}.npy")[0] for k in seq.frames])
    assert float(np.abs(got - want).max()) <= 1e-4 * float(np.abs(want).max())
    # and liquid eval reads the run as it reads its own.
    run_liquids("eval", "--run", tmp_path / "two", "--dataset", dataset_dir, "--split", "e4", "--out", tmp_path / "ev")
    assert (tmp_path / "ev" / "summary.json").is_file()


def test_a_run_killed_and_resumed_equals_one_run_uninterrupted(dataset_dir, tmp_path):
    recipe = ["--model", "cnn", "--dataset", dataset_dir, "--split", "e1", "--batch", 2, "--lr", 1e-3, "--flip",
              "--iterations", 40, "--checkpoint-every", 4, "--workers", 0, "--seed", 3]
    trainer(*recipe, "--out", tmp_path / "whole")
    run = tmp_path / "cut"
    p = subprocess.Popen([sys.executable, "-m", "liquids.torch.train", "--quiet", *map(str, recipe), "--out", str(run)],
                         env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not (run / "checkpoints" / "00000008" / "torch.pt").exists():
        assert p.poll() is None and time.monotonic() < deadline, "the run ended before it could be killed"
        time.sleep(0.005)
    p.send_signal(signal.SIGKILL)
    p.wait()
    latest = json.loads((run / "latest.json").read_text())["checkpoint"]
    assert latest != "checkpoints/00000040", "killed after it finished"
    trainer("--resume", run)
    final = "checkpoints/00000040/weights.safetensors"
    assert (run / final).read_bytes() == (tmp_path / "whole" / final).read_bytes()
    assert losses(run) == losses(tmp_path / "whole")


def test_bad_input_is_one_error_naming_the_flag_before_anything_is_written(dataset_dir, runs, tmp_path):
    out = tmp_path / "run"
    cases = [
        (["--dataset", tmp_path / "nowhere"], "--dataset"),
        (["--dataset", dataset_dir, "--batch", 3], "WORLD_SIZE"),
        (["--dataset", dataset_dir, "--task", "tracking", "--split", "e3", "--init", runs["cnn"]], "--init"),
        (["--dataset", dataset_dir, "--init", "e1-lsmt"], "e1-lsmt"),
        (["--dataset", dataset_dir, "--lr", -1], "--lr"),
    ]
    if not torch.cuda.is_available():
        cases.append((["--dataset", dataset_dir, "--device", "cuda"], "--device cuda"))
    for args, named in cases:
        env = dict(ENV, WORLD_SIZE="2", RANK="0") if named == "WORLD_SIZE" else ENV
        r = trainer(*args, "--iterations", 1, "--out", out, env=env, check=False)
        assert r.returncode != 0 and named in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr, r.stderr
        assert not out.exists(), f"{args} left {out}"


def test_the_slurm_recipe_trains_and_resubmitted_resumes(dataset_dir, tmp_path):
    """docs/slurm-train.sh under a stand-in srun (one node, this machine) and scontrol: torchrun's
    c10d rendezvous, 2 gloo processes; submitted again with more iterations, it resumes."""
    import socket
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent.parent / "docs" / "slurm-train.sh"
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "srun").write_text('#!/usr/bin/env bash\nwhile [[ "$1" == --* ]]; do shift; done\nexec "$@"\n')
    (fake / "scontrol").write_text("#!/usr/bin/env bash\necho localhost\n")
    for f in ("srun", "scontrol"):
        (fake / f).chmod(0o755)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(ENV, PATH=f"{fake}:{os.environ['PATH']}", PYTHON=sys.executable, DEVICE="cpu", NPROC="2", PORT=str(port),
               SLURM_JOB_NODELIST="localhost", SLURM_JOB_NUM_NODES="1", SLURM_JOB_ID="7")
    recipe = ["--model", "cnn", "--dataset", dataset_dir, "--split", "e1", "--batch", 2, "--lr", 1e-3, "--workers", 0,
              "--checkpoint-every", 2]
    run = tmp_path / "run"
    for iterations in (2, 4):
        r = subprocess.run(["bash", str(script), str(run), *map(str, recipe), "--iterations", str(iterations)],
                           capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stderr
    assert json.loads((run / "trainer.json").read_text())["world_size"] == 2
    trainer(*recipe, "--iterations", 4, "--out", tmp_path / "one")
    close(losses(run), losses(tmp_path / "one"), 1e-5)
