"""``python -m pdejepa.train ...`` (what torchrun launches): the same as ``pdejepa train ...``."""

import os
import sys

from pdejepa.cli import main

code = main(["train", *sys.argv[1:]])
if int(os.environ.get("WORLD_SIZE", "1")) > 1:
    # With DDP over gloo, torch 2.13 aborts in C++ teardown at interpreter exit about one run
    # in ten ("terminate called without an active exception"), after all work is saved.
    # Leave without that teardown so a finished run exits with its own status.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)
sys.exit(code)
