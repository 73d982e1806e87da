"""What a corpus holds: counts per family, initial condition and split, and the paper's
corpus figure ((a) representative action schedules of each family, (b) trajectories per
family and split, branches apart, (c) initial conditions). Describing a file first reads all
of it (``storage.verify``), so a description is also a check that every chunk is intact."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pdejepa import files
from pdejepa.data import storage
from pdejepa.data.dataset import TrajectoryDataset
from pdejepa.problem import get_problem

PER_FAMILY_SHOWN = 3


def counts(ds: TrajectoryDataset) -> dict:
    """Counts by split, by family (train roots, train branches, validation) and by initial
    condition; a branch is counted under its continuation's family."""
    problem = get_problem(ds.config.problem)
    train, branch = ds.split == 0, ds.parent >= 0
    per_family = {
        f: {"train_root": int(((ds.family == i) & train & ~branch).sum()),
            "train_branch": int(((ds.family == i) & train & branch).sum()),
            "val": int(((ds.family == i) & ~train).sum())}
        for i, f in enumerate(problem.families)}
    return {"problem": problem.name,
        "n_trajectories": ds.n, "train": int(train.sum()), "val": int((~train).sum()),
        "branches": int(branch.sum()), "branch_groups": int(len(np.unique(ds.parent[branch]))),
        "exclusion_redraws": int(ds.redraws.sum()),
        "family": per_family,
        "init_kind": {k: int((ds.init_kind == i).sum()) for i, k in enumerate(problem.init_kinds)},
    }


def describe(path: str | Path, out_dir: str | Path | None = None) -> dict:
    """Verify corpus ``path`` (raising a ``ValueError`` naming what is corrupt), then write its
    counts and what was verified to ``describe.json`` and its figure to ``describe.png`` in
    ``out_dir`` (default: the corpus's folder); return the counts."""
    out = files.corpus_report_folder(path, out_dir)
    verified = storage.verify(path)
    with TrajectoryDataset(path, in_memory=False) as ds:
        c = {**counts(ds), "verified": verified}
        _figure(ds, c, out / "describe.png")
    files.write_json(out / "describe.json", c)
    return c


def _figure(ds: TrajectoryDataset, c: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    problem = get_problem(ds.config.problem)
    families, kinds = problem.families, problem.init_kinds
    fig = plt.figure(figsize=(14, 7.5))
    grid = fig.add_gridspec(3, 6)
    t = np.arange(1, ds.actions.shape[1] + 1) * problem.dt
    margin = 0.025 * (problem.action_high - problem.action_low)
    for i, fam in enumerate(families):
        ax = fig.add_subplot(grid[i // 4, i % 4])
        for j in np.flatnonzero((ds.family == i) & (ds.parent < 0))[:PER_FAMILY_SHOWN]:
            ax.plot(t, ds.actions[j], lw=1)
        ax.set(title=fam.replace("_", " "), ylim=(problem.action_low - margin, problem.action_high + margin))
        ax.tick_params(labelsize=7)
    fig.text(0.01, 0.97, "(a) representative schedules per family", fontsize=10)
    ax_b = fig.add_subplot(grid[2, :4])
    x = np.arange(len(families))
    bottom = np.zeros(len(families))
    for part, color in (("train_root", "tab:blue"), ("train_branch", "tab:cyan"), ("val", "tab:orange")):
        h = np.array([c["family"][f][part] for f in families])
        ax_b.bar(x, h, bottom=bottom, color=color, label=part.replace("_", " "))
        bottom += h
    ax_b.set_xticks(x, [f.replace("_", "\n") for f in families], fontsize=7)
    ax_b.set(ylabel="trajectories", title=f"(b) {c['n_trajectories']} trajectories: "
             f"{c['train']} train ({c['branches']} branches) / {c['val']} validation")
    ax_b.legend(fontsize=8)
    ax_c = fig.add_subplot(grid[:, 4:])
    ax_c.pie([c["init_kind"][k] for k in kinds], labels=[k.replace("_", " ") for k in kinds],
             autopct="%1.0f%%")
    ax_c.set(title="(c) initial conditions")
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    files.save_figure(fig, png, dpi=110)
    plt.close(fig)
