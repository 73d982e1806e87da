"""This machine's row of the README's timing table, every figure measured in this one run.

    python benchmarks/timings.py [--problems ns2d,transport1d,reaction_diffusion1d] [--suite]
                                 [--repeats 20] [--json FILE]

Times ``pdejepa quickstart --problem P`` for each problem as a whole process (the committed
models, a fresh output folder, the threads the command picks), the cavity's planning latency
(``benchmarks/plan_latency.py --threads 2 --precisions fp32``, and bf16 where the CPU has
AMX-BF16: ms per control step for one episode / per episode-step with 50 batched) and, with
``--suite``, the README's test command in this environment (install excluded: ``bash .ci/run``
times the install too). Prints the machine kind read from the CPU's flags, the load average and
idle cores at the start (the table is for idle machines: a busy one says so), one JSON object and
the table's Markdown row.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pdejepa.limits import positive_int

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ("ns2d", "transport1d", "reaction_diffusion1d")
SUITE = [sys.executable, "-m", "pytest", "-q", "-n", "2", "--dist", "loadfile", "tests"]  # the README's


def cpu_flags() -> tuple[str, set[str]]:
    """(vendor, flags) of the first CPU in /proc/cpuinfo (empty where there is none)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "", set()
    info = dict(line.split(":", 1) for line in text.split("\n\n")[0].splitlines() if ":" in line)
    info = {k.strip(): v.strip() for k, v in info.items()}
    return info.get("vendor_id", ""), set(info.get("flags", "").split())


def machine_kind(vendor: str, flags: set[str]) -> str:
    """The README's names for the kinds this project runs on (others: vendor and vector width)."""
    if "amx_bf16" in flags:
        return "Intel Xeon with AMX-BF16"
    if vendor == "GenuineIntel":
        return "Intel Xeon, AVX-512, no AMX" if "avx512f" in flags else "Intel, AVX2" if "avx2" in flags else "Intel"
    if vendor == "AuthenticAMD":
        return "AMD EPYC Zen 4, AVX-512" if "avx512f" in flags else "AMD EPYC, AVX2 only" if "avx2" in flags else "AMD"
    return vendor or "unknown CPU"


def timed(cmd: list[str], cwd: Path) -> float:
    """Wall seconds of ``cmd`` run to its end (a failure stops the benchmark with its output)."""
    start = time.perf_counter()
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    return seconds


def minutes(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return f"{m} min {s} s" if m else f"{s} s"


def planning(repeats: int, amx: bool) -> dict:
    cmd = [sys.executable, str(ROOT / "benchmarks" / "plan_latency.py"), "--repeats", str(repeats), "--threads", "2",
           "--precisions", "fp32,bf16" if amx else "fp32"]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True)
    out = json.loads(done.stdout[done.stdout.index("{"):])
    return {p: (out[p]["ms_per_step_1_episode"], out[p]["ms_per_episode_step_50_batched"])
            for p in ("fp32", "bf16") if p in out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", default=",".join(PROBLEMS), help="the quickstarts to time (default all three)")
    ap.add_argument("--suite", action="store_true", help="also time the README's test command (install excluded)")
    ap.add_argument("--repeats", type=positive_int, default=20, help="plan_latency.py's repeats (default 20)")
    ap.add_argument("--json", type=Path, default=None, help="also write the measurements here")
    args = ap.parse_args()
    problems = [p for p in args.problems.split(",") if p]
    unknown = sorted(set(problems) - set(PROBLEMS))
    if unknown:
        sys.exit(f"--problems: unknown {', '.join(unknown)}; known: {', '.join(PROBLEMS)}")
    sys.path.insert(0, str(ROOT / "src"))
    from pdejepa.threads import free_cores

    vendor, flags = cpu_flags()
    kind = machine_kind(vendor, flags)
    res = {"machine": kind, "cores": len(os.sched_getaffinity(0)), "load_average_at_start": os.getloadavg()[0],
           "idle_cores_at_start": free_cores(), "quickstart_seconds": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for p in problems:
            out = Path(tmp) / p
            res["quickstart_seconds"][p] = timed([sys.executable, "-m", "pdejepa.cli", "quickstart", "--problem", p,
                                                  "--out", str(out)], ROOT)
            print(f"quickstart {p:22s} {minutes(res['quickstart_seconds'][p])}", flush=True)
    res["planning_ms"] = planning(args.repeats, "amx_bf16" in flags)
    if args.suite:
        res["suite_seconds"] = timed(SUITE, ROOT)
    res["load_average_at_end"] = os.getloadavg()[0]
    print(json.dumps(res, indent=2))
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
    q = res["quickstart_seconds"]
    plan = {p: f"{one:.1f} / {many:.1f} ms" for p, (one, many) in res["planning_ms"].items()}
    busy = "" if res["idle_cores_at_start"] == res["cores"] else f", {res['idle_cores_at_start']} of {res['cores']} cores idle"
    cells = [f"{kind}{busy}", *(minutes(q[p]) if p in q else "—" for p in PROBLEMS),
             minutes(res["suite_seconds"]) if args.suite else "—", plan.get("fp32", "—"), plan.get("bf16", "—")]
    print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
