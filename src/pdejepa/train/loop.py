"""The training loop: one function, readable in one sitting (nanoGPT-style).

Run directory layout: ``metrics.jsonl`` (every logged step), TensorBoard events (when
tensorboard is installed), and checkpoints ``latest``, ``best`` (lowest validation rollout
loss) and ``step_NNNNNNN`` (periodic, the newest ``keep_periodic`` kept). Starting again in a
run directory resumes from ``latest`` bit-identically (CPU), after checking the config.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist

from pdejepa import __version__
from pdejepa.checkpoint import load_checkpoint, read_meta, save_checkpoint
from pdejepa.model.world_model import WorldModel
from pdejepa.train import losses
from pdejepa.train.config import TrainConfig
from pdejepa.train.masks import sample_masks
from pdejepa.train.objective import TrainingObjective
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
        masks = sample_masks(batch_size * k, cfg.model.grid, cfg.mask, self.gen)[0]
        masks = masks.reshape(batch_size, k, cfg.model.grid, cfg.model.grid)
        u = torch.rand(batch_size, 2, generator=self.gen)
        n_pad = torch.where(u[:, 0] < cfg.pad_prob, 1 + (u[:, 1] * (k - 1)).long().clamp(max=k - 2), 0) \
            if k > 1 else torch.zeros(batch_size, dtype=torch.long)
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
        """Drop records past ``step`` (written after the checkpoint we resume from)."""
        if not self.path.exists():
            return
        keep = [ln for ln in self.path.read_text().splitlines() if ln and json.loads(ln)["step"] <= step]
        self.path.write_text("".join(ln + "\n" for ln in keep))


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


def _meta(cfg: TrainConfig, step: int, data_path: str, extra: dict) -> dict:
    return {"model_config": cfg.model.to_dict(), "train_config": cfg.to_dict(), "step": step,
            "data": str(data_path), "pdejepa_version": __version__, **extra}


def train(cfg: TrainConfig, run_dir: str | Path, data_path: str | Path, device: str = "cpu",
          max_steps: int | None = None, progress: bool = True) -> Path:
    """Train (or resume) in ``run_dir``; stop at ``cfg.total_steps`` or after ``max_steps`` more steps."""
    from pdejepa.data.dataset import TrajectoryDataset, WindowSampler

    run_dir = Path(run_dir)
    dd = setup_distributed(device)
    torch.manual_seed(cfg.seed)
    model = WorldModel(cfg.model).to(device)
    objective = TrainingObjective(model, cfg)
    # weight decay on weight matrices only (not biases, norms, positions or the mask token)
    decays = {n: p.ndim >= 2 and n not in ("encoder.pos", "encoder.mask_token") for n, p in model.named_parameters()}
    opt = torch.optim.AdamW([{"params": [p for n, p in model.named_parameters() if decays[n]],
                              "weight_decay": cfg.weight_decay},
                             {"params": [p for n, p in model.named_parameters() if not decays[n]],
                              "weight_decay": 0.0}], lr=cfg.lr)
    dataset = TrajectoryDataset(data_path)
    k, h = cfg.model.history, cfg.horizon
    train_sampler = WindowSampler(dataset, "train", history=k, horizon=h, stride=cfg.model.stride)
    val_sampler = WindowSampler(dataset, "val", history=k, horizon=h, stride=cfg.model.stride)
    batches = Batches(train_sampler, cfg, cfg.seed, dd.rank, device)
    val_windows = Batches(val_sampler, cfg, cfg.seed + 7919, 0, "cpu").draw(cfg.val_windows, 0)

    step, best = 0, float("inf")
    if (run_dir / "latest").is_dir():
        meta = read_meta(run_dir / "latest")
        if TrainConfig.from_dict(meta["train_config"]) != cfg:
            raise ValueError(f"{run_dir} holds a run with another config; use a new --out directory "
                             f"(or delete {run_dir})")
        weights, meta, state = load_checkpoint(run_dir / "latest", with_train_state=True)
        model.load_weights({k2: v.to(device) for k2, v in weights.items()}, source=str(run_dir / "latest"))
        _restore_optimizer(opt, state, meta["optim_param_groups"])
        torch.set_rng_state(state["rng.torch"])
        step, best = meta["step"], meta.get("best_val_roll", float("inf"))
    run_dir.mkdir(parents=True, exist_ok=True)
    logger = Logger(run_dir) if dd.main else None
    if logger:
        logger.truncate_after(step)
        (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
    wrapped = objective
    if dd.world > 1:
        wrapped = torch.nn.parallel.DistributedDataParallel(objective)
    gather = global_gather if dd.world > 1 else None
    autocast = torch.autocast(device_type=device.split(":")[0], dtype=torch.bfloat16, enabled=cfg.precision == "bf16")

    def save(name: str, extra: dict | None = None) -> None:
        tensors, groups = _optimizer_tensors(opt)
        tensors["rng.torch"] = torch.get_rng_state()
        save_checkpoint(run_dir / name, model.state_dict(),
                        _meta(cfg, step, str(data_path), {"optim_param_groups": groups, "best_val_roll": best,
                                                          **(extra or {})}), tensors)

    end = cfg.total_steps if max_steps is None else min(cfg.total_steps, step + max_steps)
    local_batch = cfg.batch_size // dd.world
    bar = None
    if progress and dd.main:
        from tqdm import tqdm

        bar = tqdm(total=end, initial=step, desc="train", unit="step")
    t0, acc, n_acc = time.time(), {}, 0
    while step < end:
        lr = learning_rate(step, cfg)
        for g in opt.param_groups:
            g["lr"] = lr
        fields, actions, masks, n_pad = batches.draw(local_batch, step)
        with autocast:
            terms = wrapped(fields, actions, masks, n_pad, gather)
        opt.zero_grad(set_to_none=True)
        terms["total"].backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        step += 1
        n_acc += 1
        for key, v in terms.items():
            acc[key] = acc.get(key, 0.0) + float(v.detach())
        if bar:
            bar.update(1)
        if step % cfg.log_every == 0 or step == end:
            record = {f"train/{key}": v / n_acc for key, v in acc.items()}
            record.update(lr=lr, seconds_per_step=(time.time() - t0) / n_acc)
            if step % cfg.val_every == 0 or step == end:
                record.update(validate(objective, val_windows, cfg, device))
            acc, t0, n_acc = {}, time.time(), 0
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
                periodic = sorted(p for p in run_dir.glob("step_*") if p.is_dir())
                for old in periodic[: max(0, len(periodic) - cfg.keep_periodic)]:
                    shutil.rmtree(old)
    if bar:
        bar.close()
    if dd.world > 1:
        dist.barrier()
    return run_dir
