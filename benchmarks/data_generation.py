"""Time the generation of a corpus preset (default ``paper``) and audit pulse A against it.

    nice -n 10 python benchmarks/data_generation.py [--preset paper] [--threads 1] [--keep FILE.h5]

Prints trajectories per second, the total wall time (goal for ``paper``: <= 3 minutes on the
2-core CPU machine) and the nearest-neighbour action RMSE from pulse A to the training traces
(the paper's audit: 0.311; required >= 0.3). The file goes to a temporary folder and is
deleted unless ``--keep`` names where to move it.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from pdejepa.limits import positive_int
from pdejepa.problems.ns2d.audit import audit
from pdejepa.data.config import PRESET_NAMES, preset
from pdejepa.data.generate import generate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", choices=PRESET_NAMES, default="paper")
    p.add_argument("--threads", type=positive_int, default=1)
    p.add_argument("--keep", default=None, help="move the generated file here instead of deleting it")
    args = p.parse_args()
    if args.keep and (Path(args.keep).exists() or not Path(args.keep).resolve().parent.is_dir()):
        p.error(f"--keep {args.keep}: a new file's path in an existing folder (checked before the generation)")
    cfg = preset(args.preset)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / f"{args.preset}.h5"
        t0 = time.perf_counter()
        generate(cfg, out, threads=args.threads)
        seconds = time.perf_counter() - t0
        summary = audit(out, "A", Path(tmp) / "audit")
        result = {
            "preset": args.preset, "trajectories": cfg.n_trajectories, "threads": args.threads,
            "seconds": round(seconds, 1), "trajectories_per_s": round(cfg.n_trajectories / seconds, 1),
            "file_gib": round(out.stat().st_size / 2**30, 2), "pulse_A_nn_rmse": round(summary["nn_rmse"], 4),
        }
        if args.keep:
            shutil.move(out, args.keep)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
