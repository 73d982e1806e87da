#!/usr/bin/env bash
# docs/planning.md's "The tuned field-tracking point" table: the checkpoint's field-tracking point
# on the reported goals and seeds, run once each (UNTUNED=--untuned: the registered settings):
#   bash experiments/field_tracking.sh [CHECKPOINT] [OUT]
set -euo pipefail
CKPT=${1:-src/pdejepa/checkpoints/cpu}
OUT=${2:-out/field-tracking${UNTUNED:+-untuned}}
evaluate() { pdejepa evaluate --force --no-plots --controller field-tracking --checkpoint "$CKPT" ${UNTUNED:-} "$@" >/dev/null; }
evaluate --seeds 0-9 --out "$OUT/linear"
for t in A B C; do evaluate --target $t --seeds 0-9 --out "$OUT/$t"; done
for k in $(seq 100 109); do evaluate --target random:$k --seeds 0-2 --out "$OUT/random-$k"; done
python - "$OUT" <<'PY'
import json, sys
import numpy as np
out = sys.argv[1]
def late(run): return np.array([e["late_field_rmse"] for e in json.load(open(f"{out}/{run}/results.json"))["episodes"]])
def ci(v): return 1.96 * v.std(ddof=1) / np.sqrt(len(v))
abc = np.concatenate([late(t) for t in "ABC"])
unseen = np.concatenate([late(f"random-{k}") for k in range(100, 110)])
ms = json.load(open(f"{out}/linear/results.json"))["summary"]["plan_ms_per_episode_step"]
print(f"linear {late('linear').mean():.5f}; A / B / C", " / ".join(f"{late(t).mean():.5f}" for t in "ABC"),
      f"; A/B/C pooled {abc.mean():.5f} +- {ci(abc):.5f}; unseen {unseen.mean():.5f} +- {ci(unseen):.5f};",
      f"linear batch {ms:.1f} ms per episode-step")
PY
