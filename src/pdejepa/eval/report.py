"""Results of an evaluation: per-episode metrics, the summary with 95% CIs, regret to the
optimum, the paper-style figures, and paired comparisons of two runs on matched seeds."""

from __future__ import annotations

import collections
import math
from pathlib import Path

import numpy as np

from pdejepa import files, metrics
from pdejepa.target import Target
from pdejepa.eval.runner import Episodes
from pdejepa.problem import DEFAULT, PROBLEMS, Problem
from pdejepa.stats import paired, t_half_widths

# metric -> True when higher is better (for paired win counts); the tracked observable's
# (``late_OBS_rmse``, ``OBS_relative_error``: lower is better; ``final_OBS``: no direction) join them
SCALARS = {"native_reward": True, "late_field_rmse": False, "final_field_rmse": False,
           "action_total_variation": False}
REGULATION = {"steady_action": None, "steady_field_rmse": False}
STEADY_FRACTION = 4  # regulation metrics average the last quarter of the episode (the cavity's 50 frames)
RESULTS = "results.json"
ACTIONS_FIGURE = "actions.png"


def _metric_directions(records: list[dict]) -> dict[str, bool | None]:
    """Every scalar metric of these records with its direction (True: higher is better)."""
    out = {**SCALARS, **REGULATION}
    for key in records[0]:
        if key.startswith("late_") and key.endswith("_rmse") or key.endswith(("_relative_error", "_steady_error")):
            out.setdefault(key, False)
        elif key.startswith("final_") and key != "final_field_rmse":
            out.setdefault(key, None)
    return out


def tracked_key(problem: Problem) -> str:
    """The per-frame record of the tracked observable (the problem's ``record_key``)."""
    return problem.record_key


def figures(problem: Problem) -> tuple[str, str]:
    """What :func:`plot` writes: the tracked observable's figure (the cavity's kinetic_energy.png)
    and the actions'."""
    return f"{tracked_key(problem)}.png", ACTIONS_FIGURE


def stale_figures() -> set[str]:
    """Every figure an evaluation of any problem may have left in its directory."""
    return {name for p in PROBLEMS.values() for name in figures(p)}


def episode_records(ep: Episodes, target: Target, problem: Problem, setpoint: float | None = None,
                    regulated: str | None = None) -> list[dict]:
    """One JSON-ready dict per episode. With a
    ``setpoint`` of observable ``regulated`` (default: the tracked one; regulation), also its
    mean relative error, the mean action and the field RMSE to the target's final field, each
    over the last quarter of the episode."""
    tf, nd, obs = target.fields, len(problem.state_shape), problem.observable(problem.tracked)
    per_frame = metrics.field_rmse(ep.fields, tf, nd)
    tracked = obs(ep.fields)
    columns = {
        "native_reward": ep.returns,
        "late_field_rmse": metrics.late_field_rmse(ep.fields, tf, nd),
        "final_field_rmse": metrics.final_field_rmse(ep.fields, tf, nd),
        f"late_{problem.tracked}_rmse": metrics.late_observable_rmse(obs, ep.fields, tf),
        f"final_{problem.tracked}": tracked[:, -1],
        "action_total_variation": metrics.action_total_variation(ep.actions),
    }
    if setpoint is not None:
        steady = ep.fields.shape[1] // STEADY_FRACTION
        name = regulated or problem.tracked
        q = problem.observable(name)(ep.fields[:, -steady:])
        if setpoint != 0:
            columns[f"{name}_relative_error"] = np.mean(np.abs(q - setpoint) / abs(setpoint), axis=-1)
        else:  # a zero setpoint (u -> 0) has no relative error: the steady absolute one
            columns[f"{name}_steady_error"] = np.mean(np.abs(q), axis=-1)
        columns["steady_action"] = ep.actions[:, -steady:].mean(axis=-1)
        columns["steady_field_rmse"] = metrics.field_rmse(ep.fields[:, -steady:], tf[-1], nd).mean(axis=-1)
    records = []
    for i, seed in enumerate(ep.seeds):
        rec = {"seed": seed, **{k: float(v[i]) for k, v in columns.items()}}
        rec["field_rmse"] = per_frame[i].tolist()
        rec[tracked_key(problem)] = tracked[i].tolist()
        rec["actions"] = ep.actions[i].tolist()
        rec["plan_seconds"] = ep.plan_seconds[i].tolist()
        records.append(rec)
    return records


def summarise(records: list[dict], optimum: dict[int, float] | None = None) -> dict:
    """Mean and 95% CI half-width of every scalar metric; regret to ``optimum`` (seed -> its
    native reward) when given for every seed."""
    summary = {"episodes": len(records)}
    for key in _metric_directions(records):
        if key in records[0]:
            mean, ci = metrics.mean_ci95(np.array([r[key] for r in records]))
            summary[key] = {"mean": mean, "ci95": ci}
    per_step = np.concatenate([r["plan_seconds"] for r in records])
    summary["plan_ms_per_episode_step"] = float(1e3 * per_step.mean())
    if optimum is not None:
        missing = [r["seed"] for r in records if r["seed"] not in optimum]
        if missing:
            raise ValueError(f"the optimum has no episode for seeds {missing}")
        regret = np.array([optimum[r["seed"]] - r["native_reward"] for r in records])
        mean, ci = metrics.mean_ci95(regret)
        summary["regret_to_optimum"] = {"mean": mean, "ci95": ci}
    return summary


def write_results(out: Path, meta: dict, records: list[dict], summary: dict) -> Path:
    """``out/results.json``, atomically, in strict JSON (an undefined CI is ``null``)."""
    return files.write_json(Path(out) / RESULTS, {**meta, "summary": summary, "episodes": records}, indent=1)


def load_results(path: str | Path) -> dict:
    """An evaluation's results (a results.json or its directory), checked to be one."""
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS
    if not path.is_file():
        raise FileNotFoundError(f"no results at {path}")
    res = files.read_json(path)
    episodes = res.get("episodes") if isinstance(res, dict) else None
    if not isinstance(episodes, list) or not episodes or not all(
            isinstance(e, dict) and isinstance(e.get("seed"), int) for e in episodes):
        raise ValueError(f"{path} is not the results of a pdejepa evaluation (no list of episodes with seeds)")
    repeated = sorted(s for s, n in collections.Counter(e["seed"] for e in episodes).items() if n > 1)
    if repeated:  # one episode per seed: read by seed, a repeat would be folded into one
        raise ValueError(f"{path} holds more than one episode of seed{'s' if len(repeated) > 1 else ''} "
                         f"{', '.join(map(str, repeated))}: an evaluation runs each seed once (edited or damaged?)")
    return res


def task(res: dict) -> tuple[str, str, str]:
    """What episodes of one seed must share to pair: (problem, target, initial-state protocol)."""
    return res.get("problem", DEFAULT), res.get("target"), res.get("initial")


def optimum_rewards(path: str | Path, problem: str, target: str, initial: str) -> dict[int, float]:
    """seed -> native reward from the results of an ``optimal`` evaluation of the same task."""
    res = load_results(path)
    if res.get("controller") != "optimal":
        raise ValueError(f"{path} holds {res.get('controller')!r} results, not the optimum's")
    if task(res) != (problem, target, initial):
        raise ValueError(f"{path} is the optimum of {task(res)[0]} target {res.get('target')!r} from "
                         f"{res.get('initial')!r} initial states, not of {problem} target {target!r} from {initial!r}")
    if not isinstance(res.get("optimal"), dict):
        raise ValueError(f"{path} does not record the optimiser's settings (written by an older pdejepa): "
                         "rerun `pdejepa evaluate --controller optimal`")
    bad = next((r for r in res["episodes"] if not _finite_number(r.get("native_reward"))), None)
    if bad is not None:
        raise ValueError(f"{path}: the optimum's episode of seed {bad['seed']} has native_reward "
                         f"{bad.get('native_reward')!r}, not a finite number (a results.json edited or damaged?)")
    return {r["seed"]: r["native_reward"] for r in res["episodes"]}


def band(ax, x, rows, label, color):
    """The episode mean of ``rows`` (episodes x len(x)) with its 95% Student's t band."""
    rows = np.asarray(rows, dtype=np.float64)
    mean, ci = rows.mean(axis=0), t_half_widths(rows)
    ax.plot(x, mean, color=color, label=label)
    ax.fill_between(x, mean - ci, mean + ci, color=color, alpha=0.25, linewidth=0)


def plot(out: Path, records: list[dict], target: Target, label: str, problem: Problem) -> list[Path]:
    """The paper's panels: target vs achieved tracked observable (the cavity's KE, after its
    first ten native steps), executed vs target-generating actions (episode mean with a 95% band)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ke = np.array([r[tracked_key(problem)] for r in records])
    acts = np.array([r["actions"] for r in records])
    t = np.arange(ke.shape[1]) * problem.dt
    paths = []
    fig, ax = plt.subplots(figsize=(6, 3.5))
    skip, name = problem.skip_frames, problem.tracked_label
    target_ke = problem.observable(problem.tracked)(target.fields)[skip:]
    ax.plot(t[skip:], target_ke, "k--", label=f"target {target.name}")
    band(ax, t[skip:], ke[:, skip:], label, "C0")
    ax.set(xlabel="t", ylabel=name, title=f"{label}: {name} ({len(records)} episodes)")
    ax.set_ylim(0, 1.15 * max(target_ke.max(), float(np.percentile(ke[:, skip:], 99))))
    ax.legend()
    fig.tight_layout()
    paths.append(files.save_figure(fig, out / figures(problem)[0], dpi=120))
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(t[1:], target.actions, "k--", label="target-generating")
    band(ax, t[1:], acts, f"{label} (executed)", "C1")
    margin = 0.025 * (problem.action_high - problem.action_low)
    ax.set(xlabel="t", ylabel=problem.action_label, ylim=(problem.action_low - margin, problem.action_high + margin),
           title=f"{label}: actions")
    ax.legend()
    fig.tight_layout()
    paths.append(files.save_figure(fig, out / figures(problem)[1], dpi=120))
    plt.close(fig)
    return paths


def _finite_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def compare(a: dict, b: dict, names: tuple[str, str] = ("run A", "run B")) -> dict:
    """Paired differences A - B on matched seeds, with 95% CIs (1.96 SE and Student's t), the paired
    t test's p-value and win counts per metric.
    Episodes pair only within one task: the same problem, target and initial-state protocol.
    A metric is paired where both runs record it; one that some of a run's matched episodes lack,
    or hold as no finite number, is an error naming the run (``names``: where each was read)."""
    for key, x, y in zip(("problem", "target", "initial"), task(a), task(b)):
        if x != y:
            raise ValueError(f"the runs are of different tasks ({key} {x!r} against {y!r}): their episodes do not pair")
    ea, eb = ({r["seed"]: r for r in res["episodes"]} for res in (a, b))
    seeds = sorted(set(ea) & set(eb))
    if not seeds:
        raise ValueError("the two runs share no seed")
    out = {"a": a.get("controller"), "b": b.get("controller"), "matched_episodes": len(seeds)}
    for key, higher_better in _metric_directions(a["episodes"]).items():
        if not all(any(key in ep[s] for s in seeds) for ep in (ea, eb)):
            continue  # a metric one of the runs does not record (e.g. regulation's)
        for name, ep in zip(names, (ea, eb)):
            bad = next((s for s in seeds if not _finite_number(ep[s].get(key))), None)
            if bad is not None:
                what = (f"has {key} {ep[bad][key]!r}, not a finite number" if key in ep[bad] else
                        f"has no {key}, which other episodes record")
                raise ValueError(f"{name}: the episode of seed {bad} {what}: its pairs would be undefined (a "
                                 "results.json edited or damaged?)")
        d = np.array([ea[s][key] - eb[s][key] for s in seeds])
        mean, ci = metrics.mean_ci95(d)
        t = paired([ea[s][key] for s in seeds], [eb[s][key] for s in seeds], True)
        # ci95 is 1.96 SE as evaluate's summaries print it; ci95_t the Student's t interval (n - 1 degrees
        # of freedom) and p_value the paired t test's, as reproduce's reports print them: at 10 pairs the
        # first is 13 % narrower, at 2 six times
        entry = {"mean_difference": mean, "ci95": ci, "ci95_t": t.ci95, "p_value": t.p_value}
        if higher_better is not None:
            sign = d if higher_better else -d
            entry.update(a_wins=int((sign > 0).sum()), b_wins=int((sign < 0).sum()), ties=int((sign == 0).sum()))
        out[key] = entry
    return out
