"""The learned controller: latent MPPI on a frozen world model with a goal cost.

Per episode it encodes the target fields once; per control step it encodes the measurement,
keeps the last K latents and actions (padded at the start by the model's own rule), and asks
the goal-agnostic MPPI solver for an action, the goal entering only through the cost.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from pdejepa import threads
from pdejepa.eval.controllers import Controller
from pdejepa.plan.costs import Goal, Readouts
from pdejepa.plan.mppi import MPPIConfig, initial_plan, solve
from pdejepa.plan.operating_point import OperatingPoint, SetpointIntegrator
from pdejepa.problem import get_problem
from pdejepa.target import window_means


PRECISIONS = ("auto", "fp32", "bf16")


def cpu_has_amx_bf16() -> bool:
    """Whether this CPU reports AMX-BF16 tiles (Linux's /proc/cpuinfo flags)."""
    try:
        return "amx_bf16" in Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False


def resolve_precision(precision: str, device: torch.device) -> str:
    """``auto``: bf16 where it beats fp32, else fp32. On a CPU with AMX-BF16 bf16 planning
    measured 0.33-0.40x the fp32 time per episode-step (benchmarks/plan_latency.py); without
    AMX (AVX-512 only) it was 4x slower, and on GPUs bf16 is the native fast path. Decided by the hardware's flags,
    not a timing, so the choice does not depend on how busy the machine is."""
    if precision != "auto":
        return precision
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if cpu_has_amx_bf16() else "fp32"


class LatentMPPIController(Controller):
    """MPPI in the latent space of ``model`` (a WorldModel) for an operating point.

    ``readouts`` (:class:`pdejepa.plan.costs.Readouts`) holds what the point's cost reads: the
    field readout and the scalar probes of its observable terms, fitted for this checkpoint.
    ``precision`` "bf16" runs the predictor's layers in bfloat16 (the latents and readouts stay
    float32); "auto" picks it where the hardware makes it faster (:func:`resolve_precision`).
    """

    def __init__(self, model, point: OperatingPoint, name: str, readouts: Readouts = Readouts(),
                 mppi: MPPIConfig = MPPIConfig(), seed: int = 0, precision: str = "auto",
                 score_plans: bool = False) -> None:
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.problem = get_problem(model.config.problem)
        self.objective = point.objective
        self.objective.check_problem(self.problem)
        mppi = point.solver(mppi.within(self.problem))
        needed = self.objective.needs("readout")
        missing = sorted(n for n in needed if (readouts.field is None if n == "field" else n not in readouts.probes))
        if missing:
            raise ValueError(f"{name} (cost {point.cost!r}) needs the readouts {missing} of this checkpoint")
        for readout in [readouts.field, *readouts.probes.values()]:
            fitted = getattr(getattr(readout, "info", None), "checkpoint_id", None)  # a fitted probe's
            if fitted is not None and model.checkpoint_id is not None and fitted != model.checkpoint_id:
                raise ValueError(f"a readout of {name} was fitted on checkpoint {fitted[:12]}, not on this model's "
                                 f"{model.checkpoint_id[:12]}: load this checkpoint's (load_readouts)")
            steps = getattr(readout, "steps", None)
            if readout is not None and steps is not None and steps != mppi.horizon:
                raise ValueError(f"a readout was fitted per step for H = {steps}, but the planner's horizon "
                                 f"is {mppi.horizon}")
        if readouts.field is not None and tuple(readouts.field_shape) != tuple(model.config.state_shape):
            raise ValueError(f"the field readout reads fields of shape {tuple(readouts.field_shape)}, not this "
                             f"model's states {tuple(model.config.state_shape)}")
        self.objective.check_horizon(mppi.horizon)  # scored steps within 1..H, checked before any episode
        self.model, self.point, self.name, self.readouts, self.mppi = model, point, name, readouts, mppi
        self.stride = model.config.stride
        self.device = next(model.parameters()).device
        self.seed, self.precision = seed, resolve_precision(precision, self.device)
        self.plan_threads: dict[tuple[int, int], int] = {}  # (episodes, process threads) -> planning threads
        # with score_plans, each step's final plan's planning cost, (B,) per step: how well the solver
        # optimised (benchmarks/plan_latency.py --compare); one more rollout of one candidate a step
        self.plan_costs: list[np.ndarray] | None = [] if score_plans else None

    def _grad_mode(self):
        """Inference mode, but where the solver refines plans by autograd through the model
        (then only no_grad: inference tensors cannot enter autograd)."""
        return torch.no_grad() if self.mppi.refine_steps and self.mppi.refine == "gradient" else torch.inference_mode()

    def reset(self, target, n_episodes):
        with self._grad_mode():
            self._reset(target, n_episodes)

    def _reset(self, target, n_episodes):
        super().reset(target, n_episodes)
        self.generator = torch.Generator(device=self.device).manual_seed(self.seed)
        self.plan = initial_plan(n_episodes, self.mppi, device=self.device)
        self.carry = None
        self.z_seen = self.a_seen = self.last_action = None
        self.integrator = SetpointIntegrator.of(self.point, self.problem, n_episodes)
        fields = torch.as_tensor(np.array(target.fields), dtype=torch.float32, device=self.device)
        if self.point.fixed:  # fixed-field stabilisation holds the target's final field
            fields = fields[-1:]
        self.goals = {}
        for part in self.objective.needs("goal"):
            if part == "latent":
                self.goals[part] = self.model.encode(fields).float()
            elif part == "field":
                self.goals[part] = fields.reshape(fields.shape[0], -1)
            elif self.point.setpoint is not None:
                self.goals[part] = torch.tensor([self.point.setpoint], device=self.device)
            else:
                self.goals[part] = torch.as_tensor(self.problem.observable(part)(fields.double()), dtype=torch.float32,
                                                   device=self.device)
        if self.point.goal_window:
            self.goals.update({part: window_means(v, self.stride) for part, v in self.goals.items()
                               if part != "latent"})

    def _goal(self, t: int) -> Goal:
        """The goal of control step t: frames t + stride * h, h = 1..H (clamped to the episode)."""
        h = torch.arange(1, self.mppi.horizon + 1, device=self.device)
        goal = {}
        for part, values in self.goals.items():
            idx = (t + self.stride * h).clamp(max=values.shape[0] - 1)
            goal[part] = values[0] if self.point.fixed else values[idx]
        if self.integrator is not None:
            goal[self.integrator.part] = self.integrator.goal(torch.float32, self.device)
        latents, fields = goal.pop("latent", None), goal.pop("field", None)
        return Goal(latents, fields, goal, self.last_action)

    def _cost(self, t: int):
        """The planner's cost of control step t."""
        return self.objective.bind(self._goal(t), self.readouts, self.stride, self.problem)

    def act(self, measurement, t, mask=None):
        seen = np.asarray(measurement) if mask is None else np.asarray(measurement)[np.asarray(mask) > 0]
        if not np.isfinite(seen).all():  # the encoder would turn it into NaN actions (hidden points it never reads)
            raise ValueError("the measurement contains NaN or infinite values" + ("" if mask is None else
                                                                                 " at observed points"))
        key = (len(measurement), torch.get_num_threads())  # this batch, under the process's thread count
        # the batch's thread choice (none yet: the process's)
        with self._grad_mode(), threads.torch_threads(self.plan_threads.get(key)):
            return self._act(measurement, t, mask, key)

    def _act(self, measurement, t, mask, key):
        if self.integrator is not None:
            self.integrator.update(measurement, mask)
        # copies: a measurement may be a read-only array (a target's frames), which torch cannot share
        fields = torch.tensor(measurement, dtype=torch.float32, device=self.device)
        m = None if mask is None else torch.tensor(mask, dtype=torch.float32, device=self.device)
        with threads.torch_threads(1):  # the encoder's kernels split sums by thread count (not the planner's)
            z = self.model.encode(fields, m)[:, None]  # (B, 1, D)
        k = self.model.config.history
        if self.z_seen is None:
            self.z_seen, self.a_seen = z, torch.zeros(z.shape[0], 0, device=self.device)
        else:
            self.z_seen = torch.cat((self.z_seen, z), dim=1)[:, -k:]
            a_seen = torch.cat((self.a_seen, self.last_action[:, None]), dim=1)
            self.a_seen = a_seen[:, max(0, a_seen.shape[1] - (k - 1)):]  # the last K-1 (none at K = 1)
        z_hist, a_hist = self.model.pad_history(self.z_seen, self.a_seen)

        # episodes in blocks of ~4k candidate rows keep the predictor's activations in cache
        step = max(1, 4096 // self.mppi.n_samples)
        dtype = torch.bfloat16 if self.precision == "bf16" else None
        blocks = [(i, self.model.candidate_rollout(z_hist[i:i + step], a_hist[i:i + step], dtype))
                  for i in range(0, z_hist.shape[0], step)]

        def rollout(candidates):
            out = [block(candidates[i:i + step]) for i, block in blocks]
            return out[0] if len(out) == 1 else torch.cat(out)

        gradient = linearised = None
        if self.mppi.refine_steps and self.mppi.refine == "newton":  # (B, H) -> latents, their Jacobian
            linearised = self.model.plan_linearisation(z_hist, a_hist, dtype)
        elif self.mppi.refine_steps:
            plan_rollout = self.model.plan_rollout(z_hist, a_hist, dtype)

            def gradient(actions):  # (B, 1, H) -> (B, 1, H, D), differentiable, in the planner's precision
                return plan_rollout(actions[:, 0])[:, None]

        cost = self._cost(t)
        if key not in self.plan_threads:
            # at the batch's first step: the faster of one thread and the process's count on one
            # MPPI iteration with its own generator (nothing else moves), kept for the batch's
            # steps. Results do not depend on it (the kernels split rows, not sums, across
            # threads; tests/test_eval_latent.py). On a GPU the process's count.
            once = dataclasses.replace(self.mppi, iterations=1, refine_steps=0)

            def trial():
                solve(rollout, cost, self.plan, once, torch.Generator(self.device).manual_seed(0))

            self.plan_threads[key] = threads.fastest(trial, [1, key[1]]) if self.device.type == "cpu" else key[1]
        config = self.mppi if self.last_action is not None else self.mppi.first_plan()  # cold: no plan to refine
        with threads.torch_threads(self.plan_threads[key]):  # already set but at the first step
            result = solve(rollout, cost, self.plan, config, self.generator, self.carry, gradient, linearised)
        if self.plan_costs is not None:
            self.plan_costs.append(cost(rollout(result.plan[:, None]), result.plan[:, None])[:, 0].double().cpu().numpy())
        self.plan, self.carry, self.last_action = result.warm_start, result.carry, result.action
        return result.action.double().cpu().numpy()
