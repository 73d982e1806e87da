"""Controllers by name: the baselines (no checkpoint needed) and the latent-MPPI operating points."""

from __future__ import annotations

from pathlib import Path

from pdejepa.eval.controllers import ConstantController, Controller, ReplayController
from pdejepa.eval.latent import LatentMPPIController
from pdejepa.eval.optimal import OptimalConfig, OptimalController
from pdejepa.eval.true_model import TrueModelMPPI
from pdejepa.plan.costs import OPERATING_POINTS, OperatingPoint
from pdejepa.plan.mppi import MPPIConfig
from pdejepa.plan.probe import LinearProbe

BASELINES = ("constant-2.5", "constant-2.0", "replay", "true-mppi", "optimal")
CONTROLLERS = BASELINES + tuple(OPERATING_POINTS)


def load_model(checkpoint: str | Path):
    """(frozen WorldModel, its checkpoint directory) from a checkpoint or training-run path."""
    from pdejepa.model import WorldModel
    from pdejepa.model.world_model import resolve_checkpoint

    ckpt = resolve_checkpoint(checkpoint)
    if not ckpt.exists():
        raise FileNotFoundError(f"no checkpoint at {checkpoint}")
    return WorldModel.load(ckpt), ckpt


def build_controller(name: str, checkpoint: str | None = None, seed: int = 0, precision: str = "auto",
                     mppi: MPPIConfig = MPPIConfig(), optimal: OptimalConfig = OptimalConfig(),
                     observable: str = "ke", point: OperatingPoint | None = None) -> Controller:
    """A controller by name. ``constant-X`` accepts any X in [0, 4]; latent-MPPI points load the
    checkpoint (and, for observable costs, its probe of ``observable``); ``point`` replaces the
    named operating point's weights (see :func:`pdejepa.plan.costs.adjust_point`)."""
    if name.startswith("constant-"):
        try:
            value = float(name.split("-", 1)[1])
        except ValueError:
            raise ValueError(f"bad constant controller {name!r}; e.g. constant-2.5") from None
        return ConstantController(value)
    if name == "replay":
        return ReplayController()
    if name == "true-mppi":
        return TrueModelMPPI(mppi, seed=seed)
    if name == "optimal":
        return OptimalController(optimal)
    if name not in OPERATING_POINTS:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)} (or constant-X)")
    if checkpoint is None:
        raise ValueError(f"controller {name} plans with a world model: pass --checkpoint")
    model, ckpt = load_model(checkpoint)
    point = point or OPERATING_POINTS[name]
    probe = None
    if point.interface == "observable":
        probe = LinearProbe.load(ckpt, observable, model.checkpoint_id, model.config.latent_dim)
    return LatentMPPIController(model, point, name, probe, observable, mppi, seed, precision)
