"""The training loop: one function, readable in one sitting (nanoGPT-style).

Run directory (see :mod:`pdejepa.train.rundir`): ``metrics.jsonl`` (every logged step),
TensorBoard events (when tensorboard is installed), and checkpoints ``latest``, ``best``
(lowest validation rollout loss) and ``step_NNNNNNN`` (periodic, the newest ``keep_periodic``
kept). Starting again in a run directory resumes from its newest intact checkpoint
bit-identically (CPU), after checking the config and the corpus: an interrupted and resumed
run ends with the weights, ``best`` and logs of an uninterrupted one. A non-finite loss stops
training before its update.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist

from pdejepa import __version__, files
from pdejepa.checkpoint import check_replaceable, save_checkpoint
from pdejepa.data import storage
from pdejepa.limits import check_fits
from pdejepa.model.world_model import WorldModel
from pdejepa.train import losses, rundir
from pdejepa.train.config import TrainConfig
from pdejepa.train.masks import sample_masks
from pdejepa.train.objective import TrainingObjective, episode_start_pads
from pdejepa.train.schedule import learning_rate


@dataclass
class Dist:
    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed(device: str) -> Dist:
    """Join the process group when launched by torchrun (WORLD_SIZE > 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return Dist()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return Dist(dist.get_rank(), dist.get_world_size())


class _GatherRows(torch.autograd.Function):
    """All-gather whose backward sums every rank's gradient for our rows (VICReg's FullGatherLayer).

    Written out rather than taken from torch.distributed.nn: that one's backward left gloo
    state behind that aborted the process at exit about one run in ten.
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        parts = [torch.empty_like(x) for _ in range(dist.get_world_size())]
        dist.all_gather(parts, x.contiguous())
        return torch.cat(parts, dim=0)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        grad = grad.clone(memory_format=torch.contiguous_format)  # all_reduce is in place
        dist.all_reduce(grad)
        rows = grad.shape[0] // dist.get_world_size()
        return grad[dist.get_rank() * rows:(dist.get_rank() + 1) * rows]


def global_gather(x: torch.Tensor) -> torch.Tensor:
    """All ranks' rows concatenated, differentiable (VICReg over the global batch)."""
    return _GatherRows.apply(x)


class Batches:
    """Training windows plus their masks and episode-start padding.

    The generator is re-seeded from (seed, rank, step) at every step, so a batch depends on
    nothing but its step: resuming needs no RNG state and is bit-identical by construction.
    """

    def __init__(self, sampler, cfg: TrainConfig, seed: int, rank: int, device: str) -> None:
        self.sampler, self.cfg, self.device = sampler, cfg, device
        self.seed, self.rank = seed, rank
        self.gen = torch.Generator()

    def draw(self, batch_size: int, step: int):
        cfg, k = self.cfg, self.cfg.model.history
        self.gen.manual_seed(((self.seed * 1_000_003 + step) * 1024 + self.rank) % (2**63))
        fields, actions = self.sampler.sample(batch_size, self.gen)
        masks = sample_masks(batch_size * k, cfg.model.grid, cfg.mask, self.gen, dims=cfg.model.dims)[0]
        masks = masks.reshape(batch_size, k, *cfg.model.state_shape[:-1])
        u = torch.rand(batch_size, 2, generator=self.gen)
        n_pad = episode_start_pads(u, k, cfg.pad_prob)
        to = lambda x: x.to(self.device, non_blocking=True)  # noqa: E731
        return to(fields), to(actions), to(masks), to(n_pad)


def _optimizer_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], list]:
    sd = opt.state_dict()
    tensors = {f"optim.{i}.{k}": v for i, st in sd["state"].items() for k, v in st.items()}
    return tensors, sd["param_groups"]


def _restore_optimizer(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], groups: list) -> None:
    state: dict[int, dict] = {}
    for name, v in tensors.items():
        if name.startswith("optim."):
            _, i, k = name.split(".", 2)
            state.setdefault(int(i), {})[k] = v
    opt.load_state_dict({"state": state, "param_groups": groups})


class Logger:
    """JSONL always; TensorBoard when available."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / "metrics.jsonl"
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(run_dir / "tb"))
        except ImportError:
            self.tb = None

    def log(self, step: int, record: dict) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps({"step": step, **record}) + "\n")
        if self.tb:
            for k, v in record.items():
                if isinstance(v, (int, float)):
                    self.tb.add_scalar(k, v, step)
            self.tb.flush()

    def truncate_after(self, step: int) -> None:
        """Drop records past ``step`` (written after the checkpoint we resume from) and a last
        line torn by a kill mid-append; the file is replaced atomically."""
        if not self.path.exists():
            return
        lines = [ln for ln in self.path.read_text().splitlines() if ln.strip()]
        keep = []
        for i, line in enumerate(lines):
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                if i == len(lines) - 1:
                    break
                raise ValueError(f"{self.path}: record {i + 1} is not JSON (the file was edited?)") from None
            if not isinstance(record, dict) or type(record.get("step")) is not int:
                raise ValueError(f"{self.path}: record {i + 1} is not a metrics record with an integer step "
                                 "(the file was edited?)")
            if record["step"] <= step:
                keep.append(line)
        files.write_text(self.path, "".join(ln + "\n" for ln in keep))


@torch.no_grad()
def validate(objective: TrainingObjective, windows, cfg: TrainConfig, device: str) -> dict:
    """Loss terms on fixed validation windows (fixed masks), plus the effective rank and mean
    per-coordinate std of the unmasked validation latents."""
    objective.eval()
    fields, actions, masks, n_pad = windows
    out: dict[str, float] = {}
    lat = []
    for i in range(0, fields.shape[0], 128):
        sl = slice(i, i + 128)
        terms = objective(fields[sl].to(device), actions[sl].to(device), masks[sl].to(device), n_pad[sl].to(device))
        for key, v in terms.items():
            out[f"val/{key}"] = out.get(f"val/{key}", 0.0) + float(v) * fields[sl].shape[0]
        lat.append(objective.model.encode(fields[sl, -1].to(device)).float().cpu())
    out = {k: v / fields.shape[0] for k, v in out.items()}
    z = torch.cat(lat)
    out["val/effective_rank"] = losses.effective_rank(z)
    out["val/latent_std"] = float(z.std(0).mean())
    objective.train()
    return out


def _meta(cfg: TrainConfig, step: int, data_path: Path, fingerprint: str, extra: dict) -> dict:
    return {"model_config": cfg.model.to_dict(), "train_config": cfg.to_dict(), "step": step,
            "data": str(data_path), "data_fingerprint": fingerprint, "pdejepa_version": __version__,
            "torch_threads": torch.get_num_threads(), **extra}  # (a resume on another count is not bit for bit)


def _check_resumable(ckpt: Path, meta: dict, cfg: TrainConfig, data_path: Path, fingerprint: str) -> None:
    """Refuse to resume under another config or on another corpus (a moved copy is the same one)."""
    try:
        stored = TrainConfig.from_dict(meta.get("train_config"))
    except ValueError as e:
        raise ValueError(f"{ckpt / 'meta.json'}: train_config: {e}") from None
    if meta.get("step", 0) <= cfg.main_steps:  # the branch stage has not started: its settings may change
        stored = dataclasses.replace(stored, branch=cfg.branch)
    if stored != cfg:
        raise ValueError(f"{ckpt.parent} holds a run with another config; use a new --out directory "
                         f"(or delete {ckpt.parent})")
    if meta.get("data_fingerprint") != fingerprint:
        raise ValueError(f"{ckpt.parent} was trained on another corpus ({meta.get('data')}) than {data_path}; "
                         f"resume with that corpus or use a new --out directory")


def _kept(run_dir: Path) -> str:
    """What a stopped run leaves, in words: its checkpoints of earlier steps, or none."""
    if any((run_dir / name).is_dir() for name in ("latest", "best")) or rundir.periodic(run_dir):
        return f"the checkpoints in {run_dir} are from earlier steps"
    return "no checkpoint was written (no step finished)"


def attention_kernel(cfg: TrainConfig, device: str):
    """The attention kernel the run computes with (``cfg.attention``, on the CPU)."""
    from torch.nn.attention import SDPBackend, sdpa_kernel

    return sdpa_kernel(SDPBackend.MATH) if cfg.attention == "math" and device == "cpu" else contextlib.nullcontext()


def _log_window(sums: dict[str, float], steps: int) -> dict[str, torch.Tensor]:
    """The logging accumulators as training state (float64 holds a Python float exactly)."""
    return {"log.steps": torch.tensor(steps), **{f"log.sum.{k}": torch.tensor(v, dtype=torch.float64)
                                                for k, v in sums.items()}}


def train(cfg: TrainConfig, run_dir: str | Path, data_path: str | Path, device: str = "cpu",
          max_steps: int | None = None, progress: bool = True) -> Path:
    """Train (or resume) in ``run_dir``; stop at ``cfg.total_steps`` or after ``max_steps`` more
    steps. The main process holds the run directory's lock throughout."""
    from pdejepa.data.dataset import TrajectoryDataset

    run_dir, data_path = Path(run_dir), Path(data_path)
    files.check_output_kind(run_dir, "training run")
    dd = setup_distributed(device)
    if cfg.branch.steps and dd.world > 1:
        raise ValueError("the branch stage (branch.steps > 0) runs in one process: train without torchrun, "
                         "or set branch.steps=0")
    # the corpus is checked before the run's lock is taken: a refused corpus leaves nothing behind
    fingerprint = storage.fingerprint(data_path)
    dataset = TrajectoryDataset(data_path)
    if dataset.config.problem != cfg.model.problem:
        raise ValueError(f"{data_path} holds {dataset.config.problem} trajectories, the model is of {cfg.model.problem}; "
                         f"pass --problem {dataset.config.problem} (or the {cfg.model.problem} corpus)")
    window_frames = (cfg.batch_size + cfg.val_windows) * (cfg.model.history + cfg.horizon)
    check_fits(window_frames * math.prod(cfg.model.state_shape) * 4,
               f"the windows' frames (batch_size {cfg.batch_size} + val_windows {cfg.val_windows}, each history "
               f"{cfg.model.history} + horizon {cfg.horizon} frames)")
    if cfg.branch.steps:
        from pdejepa.problem import get_problem
        from pdejepa.train.branch_stage import check_fits as check_branch_fits
        hold = get_problem(cfg.model.problem).hold
        check_branch_fits(cfg, -(-dataset.n_frames // hold), hold)
    with files.exclusive(run_dir, "training run") if dd.main else contextlib.nullcontext(), attention_kernel(cfg, device):
        _train(cfg, run_dir, data_path, dataset, fingerprint, dd, device, max_steps, progress)
    if dd.world > 1:
        dist.barrier()
    return run_dir


def _train(cfg: TrainConfig, run_dir: Path, data_path: Path, dataset, fingerprint: str, dd: Dist, device: str,
           max_steps: int | None, progress: bool) -> None:
    from pdejepa.data.dataset import WindowSampler

    resume = rundir.resume_point(run_dir)  # refuses a run's history without an intact checkpoint
    if resume:
        _check_resumable(resume[0], resume[2], cfg, data_path, fingerprint)
    torch.manual_seed(cfg.seed)
    model = WorldModel(cfg.model).to(device)
    objective = TrainingObjective(model, cfg)
    # weight decay on weight matrices only (not biases, norms, positions or the mask token)
    decays = {n: p.ndim >= 2 and n not in ("encoder.pos", "encoder.mask_token") for n, p in model.named_parameters()}
    opt = torch.optim.AdamW([{"params": [p for n, p in model.named_parameters() if decays[n]],
                              "weight_decay": cfg.weight_decay},
                             {"params": [p for n, p in model.named_parameters() if not decays[n]],
                              "weight_decay": 0.0}], lr=cfg.lr)
    k, h = cfg.model.history, cfg.horizon
    train_sampler = WindowSampler(dataset, "train", history=k, horizon=h, stride=cfg.model.stride)
    val_sampler = WindowSampler(dataset, "val", history=k, horizon=h, stride=cfg.model.stride)
    batches = Batches(train_sampler, cfg, cfg.seed, dd.rank, device)
    val_windows = Batches(val_sampler, cfg, cfg.seed + 7919, 0, "cpu").draw(cfg.val_windows, 0)

    step, best, acc, n_acc = 0, float("inf"), {}, 0  # acc, n_acc: sums and steps since the last record
    if resume:
        ckpt, weights, meta, state = resume
        if ckpt.name != "latest" and dd.main:
            print(f"{run_dir / 'latest'} is missing or broken: resuming from {ckpt.name} (step {meta['step']})")
        trained_on = meta.get("torch_threads")
        if trained_on not in (None, torch.get_num_threads()) and dd.main:
            print(f"{run_dir} trained on {trained_on} torch threads and resumes on {torch.get_num_threads()}: it "
                  f"continues, but not bit for bit as a run on {trained_on} would (pass --threads {trained_on})",
                  file=sys.stderr)
        model.load_weights({k2: v.to(device) for k2, v in weights.items()}, source=str(ckpt))
        step = meta["step"]
        try:  # (the state is hashed: what fails here was written by other code)
            if step < cfg.main_steps:  # (past them the optimizer state is the branch stage's)
                _restore_optimizer(opt, state, meta["optim_param_groups"])
            torch.set_rng_state(state["rng.torch"])
            acc = {name[len("log.sum."):]: v.item() for name, v in state.items() if name.startswith("log.sum.")}
            n_acc = int(state["log.steps"])
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise ValueError(f"{ckpt / 'train_state.safetensors'} is not this run's training state ({e}); "
                             "it cannot be resumed") from None
        best = float("inf") if meta.get("best_val_roll") is None else meta["best_val_roll"]  # null: none yet
    if step < cfg.total_steps and max_steps != 0:  # the checkpoints a resumed run replaces, before its first step
        for name in ("latest", "best"):  # (the run's own: one its resume found broken is replaced)
            check_replaceable(run_dir / name, damaged_ok=True)
    logger = None
    if dd.main:
        files.make_folder(run_dir)
        rundir.remove_temporaries(run_dir)
        logger = Logger(run_dir)
        logger.truncate_after(step)
        files.write_json(run_dir / "config.json", cfg.to_dict())
    wrapped = objective
    if dd.world > 1:
        wrapped = torch.nn.parallel.DistributedDataParallel(objective)
    gather = global_gather if dd.world > 1 else None
    autocast = torch.autocast(device_type=device.split(":")[0], dtype=torch.bfloat16, enabled=cfg.precision == "bf16")

    def save(name: str, extra: dict | None = None, optimizer: torch.optim.Optimizer = opt,
             log: tuple[dict, int] | None = None, at: int | None = None) -> None:
        """Checkpoint ``name`` of step ``at`` (default the main stages' current step)."""
        tensors, groups = _optimizer_tensors(optimizer)
        tensors["rng.torch"] = torch.get_rng_state()
        tensors.update(_log_window(*(log or (acc, n_acc))))
        save_checkpoint(run_dir / name, model.state_dict(),
                        _meta(cfg, step if at is None else at, data_path, fingerprint,
                              {"optim_param_groups": groups, "best_val_roll": best, **(extra or {})}), tensors,
                        damaged_ok=True)  # (the run's own checkpoints: a broken one is replaced)

    end = cfg.total_steps if max_steps is None else min(cfg.total_steps, step + max_steps)
    local_batch = cfg.batch_size // dd.world
    bar = None
    if progress and dd.main:
        from tqdm import tqdm

        bar = tqdm(total=end, initial=step, desc="train", unit="step")
    t0, timed = time.time(), 0
    while step < min(end, cfg.main_steps):
        lr = learning_rate(step, cfg)
        for g in opt.param_groups:
            g["lr"] = lr
        fields, actions, masks, n_pad = batches.draw(local_batch, step)
        with autocast:
            terms = wrapped(fields, actions, masks, n_pad, gather)
        if not torch.isfinite(terms["total"]):
            values = ", ".join(f"{key} {float(v.detach()):.4g}" for key, v in terms.items())
            raise ValueError(f"the training loss of step {step + 1} is not finite ({values}); stopped before "
                             f"its update, {_kept(run_dir)}")
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        step += 1
        n_acc += 1
        timed += 1
        for key, v in terms.items():
            acc[key] = acc.get(key, 0.0) + float(v.detach())
        if bar:
            bar.update(1)
        # records and validations at their periods and at the run's last step only (not where
        # --max-steps stops), so an interrupted and resumed run logs what an uninterrupted one does
        validating = step % cfg.val_every == 0 or step == cfg.main_steps
        if step % cfg.log_every == 0 or validating:
            record = {f"train/{key}": v / n_acc for key, v in acc.items()}
            record.update(lr=lr, seconds_per_step=(time.time() - t0) / timed)
            if validating:
                record.update(validate(objective, val_windows, cfg, device))
            acc, n_acc, t0, timed = {}, 0, time.time(), 0
            if logger:
                logger.log(step, record)
                if bar:
                    bar.set_postfix(roll=f"{record['train/roll']:.3f}", act=f"{record['train/act']:.3f}")
                if "val/roll" in record and record["val/roll"] < best:
                    best = record["val/roll"]
                    save("best", {"val": record})
        if dd.main and (step % cfg.ckpt_every == 0 or step == end):
            save("latest")
            if step % cfg.ckpt_every == 0:
                save(f"step_{step:07d}")
                rundir.prune_periodic(run_dir, cfg.keep_periodic, step)
    if cfg.branch.steps and step >= cfg.main_steps:
        _branch_stage(cfg, run_dir, model, dataset, device, step, end, state if resume and resume[2]["step"] == step
                      else None, resume[2] if resume else None, save, logger, bar)
    if bar:
        bar.close()


def _branch_stage(cfg: TrainConfig, run_dir: Path, model: WorldModel, dataset, device: str, step: int, end: int,
                  state, meta, save, logger, bar) -> None:
    """The branch stage (:mod:`pdejepa.train.branch_stage`) from ``step`` to ``end``, its optimizer
    restored from a checkpoint's ``state`` when resuming inside it; at the run's end, the field
    readout it fits, beside ``latest``."""
    from pdejepa.problem import get_problem
    from pdejepa.train import branch_stage as bs

    if device != "cpu":
        raise ValueError("the branch stage simulates its branches on the CPU: train with --device cpu")
    problem = get_problem(cfg.model.problem)
    plant = problem.make_plant()
    model.eval()  # (no dropout; the encoder is frozen)
    opt = torch.optim.AdamW(bs.freeze_all_but_predictor(model), lr=cfg.branch.lr, weight_decay=0.0)
    if state is not None and step > cfg.main_steps:
        _restore_optimizer(opt, state, meta["optim_param_groups"])
    windows = bs.BranchWindows(model, cfg, bs.DecisionFrames(model, dataset, "train", problem.hold), plant)
    val = bs.validation_windows(model, cfg, dataset, plant)
    gen, acc, n_acc, t0 = torch.Generator(), 0.0, 0, time.time()
    if state is not None and step > cfg.main_steps:  # the log window a killed run had open
        acc, n_acc = float(state.get("log.sum.branch_roll", torch.tensor(0.0))), int(state["log.steps"])
    while step < end:
        lr = bs.stage_lr(step, cfg)
        for g in opt.param_groups:
            g["lr"] = lr
        gen.manual_seed(((cfg.seed * 1_000_003 + step) * 1024 + 1023) % (2**63))  # the step's batch alone
        loss = bs.stage_loss(model, windows.draw(cfg.branch.batch_size, gen, step))
        if not torch.isfinite(loss):
            raise ValueError(f"the branch stage's loss at step {step + 1} is not finite ({float(loss):.4g}); stopped "
                             f"before its update, {_kept(run_dir)}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step, n_acc, acc = step + 1, n_acc + 1, acc + float(loss.detach())
        if bar:
            bar.update(1)
        validating = step % cfg.val_every == 0 or step == cfg.total_steps
        if step % cfg.log_every == 0 or validating:
            record = {"train/branch_roll": acc / n_acc, "lr": lr, "seconds_per_step": (time.time() - t0) / n_acc}
            if validating:
                record.update(bs.validate(model, val))
            logger.log(step, record)
            acc, n_acc, t0 = 0.0, 0, time.time()
        if step % cfg.ckpt_every == 0 or step == end:
            save("latest", optimizer=opt, log=({"branch_roll": acc}, n_acc), at=step)
            if step % cfg.ckpt_every == 0:
                save(f"step_{step:07d}", optimizer=opt, log=({"branch_roll": acc}, n_acc), at=step)
                rundir.prune_periodic(run_dir, cfg.keep_periodic, step)
    latest = run_dir / "latest"
    if step == cfg.total_steps and cfg.branch.readout_branches and not (latest / "probe-field.json").exists():
        saved = WorldModel.load(latest)  # its checkpoint id names the readout's weights
        readout = bs.fit_field_readout(saved, cfg, dataset, bs.BranchWindows(saved, cfg, windows.frames, plant))
        readout.save(latest)
        logger.log(step, {"branch/readout_r2_validation": readout.info.r2_validation,
                          "branch/readout_r2_test": readout.info.r2_test})
