"""Action-space out-of-distribution audit: how far a schedule is from every training trace.

The distance is the action RMSE over the episode's native steps, sqrt(mean_k (a_k - b_k)^2),
as in the paper's audit of pulse A (nearest training trace at 0.311). The figure reproduces
the paper's: (a) the schedule and its nearest training trace, (b) the empirical CDF of the
distances for the schedule and for a period-0.1 cosine comparator, 2 + 1.5 cos(2 pi t / 0.1)
(centred in the action range with a swing of 1.5, so it stays in [0.5, 3.5]), with dotted lines
at each one's nearest-trace distance.

A range of the seeded random pulse family, ``random:LO-HI`` (LO..HI inclusive, see
``pdejepa.problems.ns2d.targets``), is audited without figures: ``audit_range`` reads the training
traces once and writes each member's nearest-trace distance and that trace's family to
``audit_random-LO-HI.json``. Output files never carry
the spec's ``:`` (``random:7`` writes ``audit_random-7.*``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from pdejepa import files
from pdejepa.limits import MAX_RANGE_MEMBERS
from pdejepa.problems.ns2d import NS2D
from pdejepa.data import storage
from pdejepa.data.dataset import TrajectoryDataset
from pdejepa.problems.ns2d.solver import DEFAULT_CONFIG
from pdejepa.problems.ns2d.targets import RANDOM_K_MAX, RANDOM_PREFIX, TARGET_NAMES, load_target, random_index, schedule

_RANGE_RE = re.compile(r"random:([0-9]+)-([0-9]+)")


def action_rmse(schedule: np.ndarray, traces: np.ndarray) -> np.ndarray:
    """RMSE between one schedule (T,) and each trace (N, T), in float64."""
    diff = np.asarray(traces, np.float64) - np.asarray(schedule, np.float64)
    return np.sqrt((diff**2).mean(axis=1))


def cosine_comparator(n_steps: int = DEFAULT_CONFIG.n_steps, dt: float = DEFAULT_CONFIG.dt) -> np.ndarray:
    """2 + 1.5 cos(2 pi t / 0.1) at the schedules' sample times t_{k+1} = (k+1) dt."""
    t = np.arange(1, n_steps + 1) * dt
    return 2.0 + 1.5 * np.cos(2 * np.pi * t / 0.1)


def file_stem(name: str) -> str:
    """A schedule's name as used in output file names: ``:`` becomes ``-`` (random:7 -> random-7)."""
    return name.replace(":", "-")


def expand_schedules(spec: str) -> list[str] | None:
    """``random:LO-HI`` -> [random:LO, ..., random:HI] (both ends included); None for any other
    spec. A ValueError for an empty or out-of-range range."""
    m = _RANGE_RE.fullmatch(spec)
    if m is None:
        return None
    lo, hi = int(m.group(1)), int(m.group(2))
    if not lo <= hi <= RANDOM_K_MAX:
        raise ValueError(f"bad schedule range {spec!r}: expected random:LO-HI with 0 <= LO <= HI <= 2**31-1, "
                         "e.g. random:100-109")
    if hi - lo + 1 > MAX_RANGE_MEMBERS:
        raise ValueError(f"schedule range {spec!r} names {hi - lo + 1} members, more than {MAX_RANGE_MEMBERS}; "
                         "split it into several audits")
    return [f"{RANDOM_PREFIX}{k}" for k in range(lo, hi + 1)]


def _train_traces(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(train indices, their actions (N, T), family codes, parents) of corpus ``path``, verified
    first (the actions alone have no checksum of their own: a chunk's CRC covers its fields too)."""
    storage.verify(path)
    with TrajectoryDataset(path, in_memory=False) as ds:
        if ds.config.problem != "ns2d":
            raise ValueError(f"{path} is a {ds.config.problem} corpus; data audit compares the cavity's target "
                             "schedules with its corpus's actions")
        train = ds.indices("train")
        traces, family, parent = ds.actions[train], ds.family[train], ds.parent[train]
    if len(train) == 0:
        raise ValueError(f"{path} has no training trajectories to audit against")
    return train, traces, family, parent


def _schedule_actions(spec: str) -> np.ndarray:
    """A schedule's actions (T,); named and random:K schedules without rolling them out."""
    if spec in TARGET_NAMES or random_index(spec) is not None:
        return schedule(spec)[1]
    return load_target(spec).actions


def _nearest(path: str | Path, specs) -> tuple[int, dict[str, dict]]:
    train, traces, family, _ = _train_traces(path)
    out = {}
    for spec in specs:
        d = action_rmse(_schedule_actions(spec), traces)
        nn = int(np.argmin(d))
        out[spec] = {"nn_rmse": float(d[nn]), "nn_family": NS2D.families[family[nn]], "nn_index": int(train[nn])}
    return len(train), out


def audit_range(path: str | Path, spec: str, out_dir: str | Path | None = None) -> dict:
    """The nearest-trace distance and family of every member of ``random:LO-HI``; writes
    ``audit_random-LO-HI.json`` (no figure) into ``out_dir`` (default: the corpus's folder)."""
    specs = expand_schedules(spec)
    if specs is None:
        raise ValueError(f"bad schedule range {spec!r}: expected random:LO-HI, e.g. random:100-109")
    out = files.corpus_report_folder(path, out_dir)
    n_train, per = _nearest(path, specs)
    d = np.array([r["nn_rmse"] for r in per.values()])
    summary = {
        "corpus": str(path), "schedules": f"{specs[0]}-{specs[-1][len(RANDOM_PREFIX):]}",
        "n_schedules": len(specs), "n_train_traces": n_train,
        "nn_rmse_min": float(d.min()), "nn_rmse_median": float(np.median(d)), "nn_rmse_max": float(d.max()),
        "results": per,
    }
    files.write_json(out / f"audit_{file_stem(summary['schedules'])}.json", summary)
    return summary


def audit(path: str | Path, spec: str, out_dir: str | Path | None = None) -> dict:
    """Distances from schedule ``spec`` (linear, A, B, C, random:K or a .npy file) to the
    training traces of corpus ``path``; writes ``audit_<name>.{png,json,txt}`` (``:`` in the
    name written as ``-``) into ``out_dir`` (default: the corpus's folder) and returns the
    summary."""
    target = load_target(spec)
    out = files.corpus_report_folder(path, out_dir)
    train, traces, family, parent = _train_traces(path)
    d = action_rmse(target.actions, traces)
    d_cos = action_rmse(cosine_comparator(len(target.actions)), traces)
    nn = int(np.argmin(d))
    summary = {
        "corpus": str(path), "schedule": target.name, "n_train_traces": len(train),
        "nn_rmse": float(d[nn]), "nn_index": int(train[nn]), "nn_family": NS2D.families[family[nn]],
        "nn_is_branch": bool(parent[nn] >= 0),
        "quantiles": {q: float(np.quantile(d, float(q))) for q in ("0.01", "0.05", "0.5")},
        "cosine_comparator_nn_rmse": float(d_cos.min()),
    }
    stem = out / f"audit_{file_stem(target.name)}"
    _figure(target.actions, traces[nn], d, d_cos, summary, stem.with_suffix(".png"))
    files.write_json(stem.with_suffix(".json"), summary)
    files.write_text(stem.with_suffix(".txt"), summary_text(summary) + "\n")
    return summary


def summary_text(s: dict) -> str:
    q = s["quantiles"]
    return (f"schedule {s['schedule']}: nearest of {s['n_train_traces']} training traces at action RMSE "
            f"{s['nn_rmse']:.3f} (trajectory {s['nn_index']}, family {s['nn_family']}"
            f"{', a branch' if s['nn_is_branch'] else ''}); 1%/5%/50% quantiles {q['0.01']:.3f}/"
            f"{q['0.05']:.3f}/{q['0.5']:.3f}; period-0.1 cosine comparator nearest at "
            f"{s['cosine_comparator_nn_rmse']:.3f}")


def _figure(schedule, nearest, d, d_cos, s: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(1, len(schedule) + 1) * DEFAULT_CONFIG.dt
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11, 4))
    ax_a.plot(t, schedule, color="k", lw=2, label=f"schedule {s['schedule']}")
    ax_a.plot(t, nearest, color="tab:red", lw=1.2,
              label=f"nearest training trace ({s['nn_family']}, RMSE {s['nn_rmse']:.3f})")
    ax_a.set(xlabel="t", ylabel="action a(t)", ylim=(-0.1, 4.1), title="(a) schedule and nearest trace")
    ax_a.legend(fontsize=8, loc="lower left")
    for dist, color, label in ((d, "k", f"schedule {s['schedule']}"), (d_cos, "tab:blue", "period-0.1 cosine")):
        xs = np.sort(dist)
        ax_b.step(xs, np.arange(1, len(xs) + 1) / len(xs), where="post", color=color, label=label)
        ax_b.axvline(xs[0], color=color, ls=":", lw=1)
    ax_b.set(xlabel="action RMSE to training trace", ylabel="empirical CDF",
             title=f"(b) distances to {s['n_train_traces']} training traces")
    ax_b.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    files.save_figure(fig, png, dpi=120)
    plt.close(fig)
