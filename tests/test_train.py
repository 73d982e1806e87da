"""The training loop: the real CLI for a few steps, bit-exact resume, config checks, DDP
equality of the global-batch objective, the schedule."""

import json
import math
import os
import subprocess
import sys

import pytest
import torch
import torch.multiprocessing as mp

from pdejepa.checkpoint import load_checkpoint
from pdejepa.model import WorldModel
from pdejepa.train.cli import apply_overrides
from pdejepa.train.config import TRAIN_PRESETS
from pdejepa.train.loop import train
from pdejepa.train.objective import TrainingObjective
from pdejepa.train.schedule import learning_rate

TINY = apply_overrides(TRAIN_PRESETS["tiny"], ["steps=6", "continuation_steps=2", "warmup_steps=2",
                                               "log_every=2", "val_every=4", "ckpt_every=4"])


@pytest.fixture(scope="module")
def corpus(tiny_corpus):
    return tiny_corpus


def test_cli_trains_a_few_steps_and_writes_artifacts(tmp_path, corpus):
    run = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "pdejepa.cli", "train", "--preset", "tiny", "--data", str(corpus),
                    "--out", str(run), "--no-progress", "--set", "steps=4", "continuation_steps=0",
                    "warmup_steps=1", "log_every=2", "val_every=2"], check=True, capture_output=True)
    recs = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in recs] == [2, 4]
    for key in ("train/roll", "train/var", "train/cov", "train/str", "train/act", "val/roll",
                "val/effective_rank", "val/latent_std"):
        assert key in recs[-1] and math.isfinite(recs[-1][key])  # present, not NaN, not inf
    model = WorldModel.load(run)  # the run's best checkpoint
    assert model.encode(torch.zeros(1, 21, 21, 2)).shape == (1, TRAIN_PRESETS["tiny"].model.latent_dim)
    from pdejepa.cli import main

    assert main(["plot", "training", str(run)]) == 0  # the same command line, in this process
    figure = (run / "training.png").read_bytes()
    assert len(figure) > 0
    assert main(["plot", "training", str(run)]) == 2  # a file at the figure's path is replaced only when asked to
    assert (run / "training.png").read_bytes() == figure
    assert main(["plot", "training", str(run), "--force"]) == 0


@pytest.mark.parametrize("attention", ["default", "math"])
def test_resume_is_bit_identical(tmp_path, corpus, attention):
    torch.set_num_threads(1)
    cfg = apply_overrides(TINY, [f'attention="{attention}"'])
    straight = train(cfg, tmp_path / "a", corpus, progress=False)
    train(cfg, tmp_path / "b", corpus, max_steps=4, progress=False)
    assert load_checkpoint(tmp_path / "b" / "latest")[1]["step"] == 4
    resumed = train(cfg, tmp_path / "b", corpus, progress=False)
    wa, ma = load_checkpoint(straight / "latest")
    wb, mb = load_checkpoint(resumed / "latest")
    assert ma["step"] == mb["step"] == cfg.total_steps and mb["train_config"]["attention"] == attention
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    la = (tmp_path / "a" / "metrics.jsonl").read_text()
    lb = (tmp_path / "b" / "metrics.jsonl").read_text()
    strip = lambda text: [{k: v for k, v in json.loads(x).items() if k != "seconds_per_step"}  # noqa: E731
                          for x in text.splitlines()]
    assert strip(la) == strip(lb)


def test_the_math_attention_setting_computes_the_same_step_by_the_plain_kernel():
    """``attention = "math"`` changes the kernel (the fused flash one is not called), not the
    arithmetic's meaning: loss and gradients agree with the default kernel's to float rounding."""
    from torch.profiler import profile

    from pdejepa.train.loop import attention_kernel

    g = torch.Generator().manual_seed(0)
    k, h = TINY.model.history, TINY.horizon
    batch = (torch.randn(4, k + h, 21, 21, 2, generator=g), torch.rand(4, k + h - 1, generator=g) * 4,
             (torch.rand(4, k, 21, 21, generator=g) > 0.3).float(), torch.tensor([0, 1, 0, 2]))
    results = {}
    for attention in ("default", "math"):
        cfg = apply_overrides(TINY, [f'attention="{attention}"'])
        torch.manual_seed(0)
        objective = TrainingObjective(WorldModel(cfg.model), cfg)
        with profile() as prof, attention_kernel(cfg, "cpu"):
            loss = objective(*batch)["total"]
            loss.backward()
        ops = {e.key for e in prof.key_averages()}
        results[attention] = loss.detach(), [p.grad.clone() for p in objective.parameters() if p.grad is not None]
        assert any("flash_attention" in op for op in ops) == (attention == "default"), sorted(ops)
    (la, ga), (lb, gb) = results["default"], results["math"]
    assert torch.allclose(la, lb, rtol=1e-5)
    assert len(ga) == len(gb) and all(torch.allclose(a, b, rtol=1e-4, atol=1e-6) for a, b in zip(ga, gb))


def test_resume_refuses_another_config(tmp_path, corpus):
    train(TINY, tmp_path / "a", corpus, max_steps=2, progress=False)
    other = apply_overrides(TINY, ["lr=0.01"])
    with pytest.raises(ValueError, match="another config"):
        train(other, tmp_path / "a", corpus, progress=False)


def test_schedule_shape():
    cfg = TRAIN_PRESETS["paper"]
    assert learning_rate(0, cfg) == pytest.approx(3e-4 / 2000)
    assert learning_rate(1999, cfg) == pytest.approx(3e-4)
    assert learning_rate(49_999, cfg) < 1e-9
    assert learning_rate(50_000, cfg) == pytest.approx(6e-5)
    assert learning_rate(99_999, cfg) < 1e-12


def _fixed_batch():
    g = torch.Generator().manual_seed(0)
    cfg = TINY
    b, k, h = 8, cfg.model.history, cfg.horizon
    fields = torch.randn(b, k + h, 21, 21, 2, generator=g)
    actions = torch.rand(b, k + h - 1, generator=g) * 4
    masks = (torch.rand(b, k, 21, 21, generator=g) > 0.3).float()
    n_pad = torch.tensor([0, 1, 0, 2, 0, 0, 3, 0])
    return fields, actions, masks, n_pad


def _ddp_worker(rank, world, store_file, out):
    torch.set_num_threads(1)
    # A file rendezvous: no port to race for on a shared CI machine.
    torch.distributed.init_process_group("gloo", init_method=f"file://{store_file}", rank=rank, world_size=world)
    from pdejepa.train.loop import global_gather

    torch.manual_seed(0)
    obj = TrainingObjective(WorldModel(TINY.model), TINY)
    ddp = torch.nn.parallel.DistributedDataParallel(obj)
    fields, actions, masks, n_pad = _fixed_batch()
    sl = slice(rank * 4, rank * 4 + 4)
    terms = ddp(fields[sl], actions[sl], masks[sl], n_pad[sl], global_gather)
    terms["total"].backward()
    total = terms["total"].detach().clone()
    torch.distributed.all_reduce(total)
    if rank == 0:
        torch.save({"total": total / world, "var": terms["var"].detach(), "cov": terms["cov"].detach(),
                    "grads": {n: p.grad.clone() for n, p in obj.model.named_parameters()}}, out)
    # Neither rank may tear gloo down while the other still talks to it (that aborts the process).
    torch.distributed.barrier()
    torch.distributed.destroy_process_group()
    os._exit(0)  # see pdejepa/train/__main__.py: gloo DDP may abort in interpreter teardown


def test_ddp_two_ranks_equal_one_rank_on_the_global_batch(tmp_path):
    out = tmp_path / "ddp.pt"
    mp.start_processes(_ddp_worker, args=(2, str(tmp_path / "rendezvous"), str(out)), nprocs=2, join=True, start_method="spawn")
    ddp = torch.load(out)  # our own file, written just above by the test
    torch.manual_seed(0)
    obj = TrainingObjective(WorldModel(TINY.model), TINY)
    terms = obj(*_fixed_batch())
    terms["total"].backward()
    assert torch.allclose(ddp["total"], terms["total"].detach(), rtol=1e-5, atol=1e-6)
    assert torch.allclose(ddp["var"], terms["var"].detach(), rtol=1e-5, atol=1e-7)
    assert torch.allclose(ddp["cov"], terms["cov"].detach(), rtol=1e-5, atol=1e-7)
    for n, p in obj.model.named_parameters():
        assert torch.allclose(ddp["grads"][n], p.grad, rtol=1e-4, atol=1e-6), n
