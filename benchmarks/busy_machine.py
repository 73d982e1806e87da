"""The quickstart on a quiet machine and beside one busy process, side by side in one run.

    python benchmarks/busy_machine.py [--seeds 0-1] [--repeats 1] [--checkpoint CKPT] [--ours-only]

Times ``pdejepa quickstart --seeds S`` (a fresh output folder each run) as a whole process:
1. quiet, with pdejepa's thread settings (passive OpenMP wait set before torch loads, threads =
   the cores idle at start-up);
2. beside one busy process (a Python loop spinning on one core), the same settings;
3. and 4. quiet and beside the same busy process, torch's own defaults as the command had them
   before (torch imported first, so OpenMP keeps its spinning wait policy; one thread per core).
Prints each wall time (median of ``--repeats``) and the ratios to the quiet run; the goal is
row 2 within 1.5x of row 1 (``--ours-only`` runs rows 1 and 2 alone). Run it on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

SPIN = "while True: pass"
# the command as it ran before pdejepa chose thread settings: torch loaded first, so OpenMP keeps
# its default (spinning) wait policy, and one thread per core (OMP_NUM_THREADS below)
TORCH_DEFAULTS = "import sys, torch; from pdejepa.cli import main; sys.exit(main(sys.argv[1:]))"


def timed(argv: list[str], env: dict, busy: bool) -> float:
    spinner = subprocess.Popen([sys.executable, "-c", SPIN]) if busy else None
    try:
        time.sleep(0.5 if busy else 0)  # let the spinner take its core
        t0 = time.perf_counter()
        subprocess.run(argv, env=env, check=True, capture_output=True)
        return time.perf_counter() - t0
    finally:
        if spinner:
            spinner.kill()
            spinner.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0-1")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--checkpoint", default=None, help="world model with a KE probe (default: the committed cpu one)")
    ap.add_argument("--ours-only", action="store_true", help="rows 1 and 2 only (pdejepa's settings, quiet and busy)")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    model = ["--checkpoint", args.checkpoint] if args.checkpoint else []
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS")}
    with tempfile.TemporaryDirectory() as tmp:
        def quickstart(prefix: list[str], i: int) -> list[str]:
            return [*prefix, "quickstart", *model, "--seeds", args.seeds, "--out", f"{tmp}/qs{i}"]

        ours = [sys.executable, "-m", "pdejepa.cli"]
        old = [sys.executable, "-c", TORCH_DEFAULTS]
        cores = {**env, "OMP_NUM_THREADS": str(len(os.sched_getaffinity(0)))}
        runs = {"quiet, pdejepa settings": (ours, env, False), "busy, pdejepa settings": (ours, env, True),
                "quiet, torch defaults": (old, cores, False), "busy, torch defaults": (old, cores, True)}
        if args.ours_only:
            runs = {k: v for k, v in runs.items() if k.endswith("pdejepa settings")}
        seconds, i = {}, 0
        for name, (prefix, run_env, busy) in runs.items():
            times = []
            for _ in range(args.repeats):
                times.append(timed(quickstart(prefix, i), run_env, busy))
                i += 1
            seconds[name] = statistics.median(times)
            print(f"{name:26s} {seconds[name]:7.1f} s", flush=True)
    quiet = seconds["quiet, pdejepa settings"]
    print(json.dumps({"seeds": args.seeds, "repeats": args.repeats, "cores": len(os.sched_getaffinity(0)),
                      "seconds": seconds, "ratio_to_quiet": {k: v / quiet for k, v in seconds.items()}}, indent=2))


if __name__ == "__main__":
    main()
