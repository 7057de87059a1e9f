"""``python -m liquids.torch.train`` (and ``torchrun -m liquids.torch.train``)."""
import sys

from .loop import main

sys.exit(main())
