"""The one error type of the package."""

from pathlib import Path


class LiquidsError(ValueError):
    """A file that is not what our format says: the message names the file."""

    def __init__(self, path, what: str):
        self.path = Path(path) if path is not None else None
        self.what = what
        super().__init__(f"{self.path}: {what}" if self.path is not None else what)
