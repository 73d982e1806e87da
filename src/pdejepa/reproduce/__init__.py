"""``pdejepa reproduce``: the paper's tables and figures from one command (see :mod:`.cli`)."""
