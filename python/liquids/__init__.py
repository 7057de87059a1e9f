"""liquids from Python: read our datasets (:mod:`liquids.data`, :mod:`liquids.labels`), score
predictions with the slack precision/recall of ``liquids eval`` (:mod:`liquids.eval`), read
and write our checkpoints (:mod:`liquids.weights`), and, with PyTorch installed, the networks and
datasets of :mod:`liquids.torch`."""

from .data import Dataset, FrameReader, Sequence, SequenceReader, WindowReader
from .errors import LiquidsError
from .labels import Labels, decode_labels, detection_target, segmented_input, tracking_target

__version__ = "0.1.0"

__all__ = [
    "Dataset", "Sequence", "FrameReader", "WindowReader", "SequenceReader", "LiquidsError",
    "Labels", "decode_labels", "detection_target", "tracking_target", "segmented_input",
]
