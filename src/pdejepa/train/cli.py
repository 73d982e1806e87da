"""``pdejepa train`` and ``pdejepa plot training|masks``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from pdejepa import files
from pdejepa.typed_config import parse_value
from pdejepa.problem import DEFAULT, PROBLEMS
from pdejepa.train.config import TRAIN_PRESETS, TrainConfig, train_preset


def apply_overrides(cfg: TrainConfig, pairs: list[str]) -> TrainConfig:
    """``key=value`` overrides (``model.width=64``, ``mask.p_full=0.2``); values parsed as JSON
    (else taken as a string), then type- and range-checked by ``TrainConfig.from_dict``."""
    d = cfg.to_dict()
    for pair in pairs:
        if "=" not in pair:
            raise ValueError(f"--set expects key=value, got {pair!r}")
        key, raw = pair.split("=", 1)
        value = parse_value(raw)
        node, parts = d, key.split(".")
        for p in parts[:-1]:
            if p not in node or not isinstance(node[p], dict):
                raise ValueError(f"unknown config key {key!r}")
            node = node[p]
        if parts[-1] not in node:
            raise ValueError(f"unknown config key {key!r}")
        node[parts[-1]] = value
    return TrainConfig.from_dict(d)


def resolve_device(name: str) -> str:
    """The --device to train on, checked before anything runs (a bad name, a missing GPU)."""
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"--device {name!r} is not a device: cpu, cuda, cuda:N or auto") from None
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"--device {name!r}: training runs on cpu or cuda")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device {name}: no CUDA device is available to this torch ({torch.__version__})")
    if device.type == "cuda" and (device.index or 0) >= torch.cuda.device_count():
        raise ValueError(f"--device {name}: there are {torch.cuda.device_count()} CUDA device(s)")
    return name


def default_name(preset: str, problem: str) -> str:
    """``preset`` for the default problem, ``problem-preset`` for another (files, run directories)."""
    return preset if problem == DEFAULT else f"{problem}-{preset}"


def ensure_data(path: str | None, data_preset: str, problem: str = DEFAULT) -> Path:
    """The --data file, or ``data/<preset>.h5`` (``data/<problem>-<preset>.h5`` for a problem
    other than the default), generated (once) when missing."""
    if path:
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"no dataset at {p}; make one with `pdejepa data generate`")
        return p
    from pdejepa.data.config import preset
    from pdejepa.data.generate import generate

    p = Path("data") / f"{default_name(data_preset, problem)}.h5"
    if not p.is_file():
        print(f"generating the {data_preset!r} {problem} corpus at {p} (once)")
        generate(preset(data_preset, problem), p)
    return p


def add_parser(sub) -> None:
    p = sub.add_parser(
        "train", help="train the JEPA world model (resumes when the run directory has a checkpoint)",
        description="Train the world model on an offline corpus: both stages of the paper's schedule in "
        "one run. Rerunning with the same --out resumes from its newest intact checkpoint; "
        "a second run into an --out in use is refused. "
        "Multi-GPU/CPU: torchrun --nproc_per_node=N -m pdejepa.train --preset paper.")
    p.add_argument("--problem", choices=sorted(PROBLEMS), default=None,
                   help="the PDE: the model's input shape, patch, stride and action scaling (default: the preset's, "
                   f"{DEFAULT} but for a problem's own preset)")
    p.add_argument("--preset", choices=sorted(TRAIN_PRESETS), default="cpu")
    p.add_argument("--out", default=None, help="run directory (default runs/<preset>, runs/<problem>-<preset>)")
    p.add_argument("--data", default=None, help="HDF5 corpus (default data/<data_preset>.h5, data/<problem>-"
                   "<data_preset>.h5 for another problem; generated if missing)")
    p.add_argument("--device", default="auto", help="cpu, cuda, cuda:1 or auto")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many more steps (resume later)")
    p.add_argument("--set", nargs="*", action="extend", default=[], metavar="KEY=VALUE",
                   help="override config fields (repeat it or list several)")
    p.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run_train)

    plot = sub.add_parser("plot", help="figures: training curves, masking protocol")
    psub = plot.add_subparsers(dest="figure", metavar="FIGURE", required=True)
    pt = psub.add_parser("training", help="the paper's four-panel training figure from a run directory")
    pt.add_argument("run_dir")
    pt.add_argument("--out", default=None, help="PNG path (default RUN_DIR/training.png)")
    pt.add_argument("--force", action="store_true", help="replace a file already at the figure's path")
    pt.set_defaults(func=run_plot_training)
    pm = psub.add_parser("masks", help="the masking protocol: each pattern hiding about 60%%")
    pm.add_argument("--out", default="masks.png")
    pm.add_argument("--fraction", type=float, default=0.6, help="the hidden fraction drawn (default 0.6)")
    pm.add_argument("--force", action="store_true", help="replace a file already at the figure's path")
    pm.set_defaults(func=run_plot_masks)


def run_train(args) -> int:
    from pdejepa.train.loop import train

    cfg = apply_overrides(train_preset(args.preset, args.problem), args.set)
    if args.print_config:
        print(files.dumps_json(dataclasses.asdict(cfg)))
        return 0
    device = resolve_device(args.device)  # (--threads was applied, and checked, by pdejepa.cli)
    if args.max_steps is not None and args.max_steps < 1:
        raise ValueError(f"--max-steps must be >= 1, got {args.max_steps}")
    data = ensure_data(args.data, cfg.data_preset, cfg.model.problem)
    out = Path(args.out or f"runs/{default_name(args.preset, cfg.model.problem)}")
    train(cfg, out, data, device=device, max_steps=args.max_steps, progress=not args.no_progress)
    print(f"run directory: {out}")
    return 0


def run_plot_training(args) -> int:
    from pdejepa.train.plots import plot_training

    files.check_new_figure(args.out or Path(args.run_dir) / "training.png", args.force)
    out = plot_training(Path(args.run_dir), args.out)
    print(out)
    return 0


def run_plot_masks(args) -> int:
    from pdejepa.train.plots import plot_masks

    if not 0 <= args.fraction <= 1:  # (False for NaN)
        raise ValueError(f"--fraction must be a hidden fraction in [0, 1], got {args.fraction}")
    files.check_new_figure(args.out, args.force)
    print(plot_masks(Path(args.out), args.fraction))
    return 0
