"""The shipped networks: the standard experiment's eight (``e1-cnn`` ... ``e4-lstm``), the same
files ``liquids models`` lists and the binary builds in. Each is a training run trimmed to its
``config.json``, ``metrics.jsonl`` and final checkpoint, so every reader of runs reads it::

    from liquids import shipped
    shipped.names()                  # ['e1-cnn', 'e1-mfcnn', ..., 'e4-lstm']
    shipped.entry("e1-lstm")         # its results on its test split and the commit that trained it
    run = shipped.path("e1-lstm")    # its run directory
    net = liquids.torch.models.load("e1-lstm")

The files are found in ``$LIQUIDS_MODELS`` when set, else in the package (``liquids/_models``,
the repository's ``models/``, installed with it).
"""

import json
import os
from pathlib import Path
from typing import Dict, List

from .errors import LiquidsError

INDEX = "index.json"
FORMAT = 1


def models_dir() -> Path:
    """The directory holding ``index.json`` and one run per shipped network."""
    env = os.environ.get("LIQUIDS_MODELS")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent / "_models"


def index() -> Dict:
    """``models/index.json``: ``{"format": 1, "models": [...]}``, each entry with its name,
    experiment, kind, task, preset, iterations, results (best F1 at slack 2 with its 95 %
    interval, average precision, test sequences and frames), provenance (commit, command,
    date, training seconds), weights path and SHA-256. Empty when none are installed."""
    path = models_dir() / INDEX
    if not path.is_file():
        return {"format": FORMAT, "models": []}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise LiquidsError(path, f"not JSON ({e})") from None
    if data.get("format") != FORMAT:
        raise LiquidsError(path, f"format {data.get('format')}, this package reads format {FORMAT}")
    return data


def names() -> List[str]:
    """The shipped networks' names, in the index's order."""
    return [m["name"] for m in index()["models"]]


def entry(name: str) -> Dict:
    """The index entry of ``name``; an unknown name raises, listing the names."""
    for m in index()["models"]:
        if m["name"] == name:
            return m
    listed = ", ".join(names()) or "none installed"
    raise LiquidsError(None, f"{name}: not a shipped network (shipped: {listed})")


def path(name: str) -> Path:
    """The run directory of the shipped network ``name`` (``load`` and every run reader take
    it); an unknown name raises, listing the names."""
    entry(name)
    return models_dir() / name


def is_name(value) -> bool:
    """Whether ``value`` names a shipped network rather than a path that exists."""
    return isinstance(value, str) and not Path(value).exists() and value in names()
