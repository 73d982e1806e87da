"""``python -m pdejepa.train ...`` (what torchrun launches): the same as ``pdejepa train ...``."""

import sys

from pdejepa.cli import main

sys.exit(main(["train", *sys.argv[1:]]))
