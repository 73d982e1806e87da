#!/usr/bin/env bash
# Every control number the README reports for the committed cpu checkpoint, in one script.
#   bash scripts/cpu_results.sh [CHECKPOINT] [DATA]
# Needs the paper corpus (pdejepa data generate --preset paper --out data/paper.h5).
# Writes out/<task>/results.json (+ plots), replacing earlier ones, and prints each summary.
# The README's numbers are fp32 (PRECISION=fp32, the default here; `auto` picks bf16 on AMX CPUs).
# WITH_TRUE_MPPI=1, WITH_KE_SCREEN=1 and WITH_PROBE_STUDY=1 add the optional sections below.
set -euo pipefail
CKPT=${1:-src/pdejepa/checkpoints/cpu}
DATA=${2:-data/paper.h5}
OUT=out
export PRECISION=${PRECISION:-fp32}
evaluate() { pdejepa evaluate --force --precision "$PRECISION" "$@"; }
summary() { python - "$1" <<'PY'
import json, sys
r = json.load(open(sys.argv[1] + "/results.json")); s = r["summary"]
keys = ["native_reward", "late_field_rmse", "final_field_rmse", "late_ke_rmse", "regret_to_optimum",
        "ke_relative_error", "steady_action", "steady_field_rmse"]
point = r.get("operating_point") or {}
print(r["controller"], point.get("cost", ""), r["target"], s["episodes"], "episodes:",
      {k: (round(s[k]["mean"], 5), round(s[k]["ci95"], 5)) for k in keys if k in s},
      "plan ms/episode-step", round(s["plan_ms_per_episode_step"], 1))
PY
}
[ -f "$CKPT/probe-ke.json" ] || pdejepa probe fit --checkpoint "$CKPT" --data "$DATA"
pdejepa quickstart --checkpoint "$CKPT" --precision "$PRECISION" --out $OUT/quickstart
pdejepa compare $OUT/quickstart/ke-tracking $OUT/quickstart/latent-tracking
evaluate --controller optimal --seeds 0-49 --out $OUT/optimal-50 --no-plots; summary $OUT/optimal-50
evaluate --controller constant-2.5 --seeds 0-49 --optimum $OUT/optimal-50 --out $OUT/constant-50 --no-plots
summary $OUT/constant-50
for c in ke-reward latent-reward; do
  evaluate --checkpoint "$CKPT" --controller $c --seeds 0-49 --optimum $OUT/optimal-50 --out $OUT/$c-50
  summary $OUT/$c-50
done
pdejepa compare $OUT/ke-reward-50 $OUT/latent-reward-50
for c in ke-regulate latent-regulate; do
  evaluate --checkpoint "$CKPT" --controller $c --seeds 0-9 --out $OUT/$c; summary $OUT/$c
done
if [ "${WITH_TRUE_MPPI:-0}" = 1 ]; then  # about 8 minutes on 2 cores
  evaluate --controller true-mppi --seeds 0-9 --out $OUT/true-mppi-10 --no-plots; summary $OUT/true-mppi-10
fi
if [ "${WITH_KE_SCREEN:-0}" = 1 ]; then  # the paper's linear KE cost-scale screen (lambda_a 0.05), about 7 minutes
  for beta in 10 25 50 200 400; do
    evaluate --checkpoint "$CKPT" --controller ke-tracking --cost "ke:$beta + action:0.05" --seeds 0-9 \
      --out $OUT/screen/ke-$beta --no-plots; summary $OUT/screen/ke-$beta
    pdejepa compare $OUT/screen/ke-$beta $OUT/quickstart/latent-tracking | python -c \
      "import json,sys; c=json.load(sys.stdin)['late_field_rmse']; print('late field RMSE: KE wins', c['a_wins'], 'of', c['a_wins']+c['b_wins']+c['ties'])"
  done
fi
for sig in A B C; do  # the paper's aperiodic suite: KE (1, 0, lambda_T 0.004) against latent-L2 (1, 0)
  for c in ke-aperiodic latent-tracking; do
    evaluate --checkpoint "$CKPT" --controller $c --target $sig --seeds 0-9 --out $OUT/$sig-$c; summary $OUT/$sig-$c
  done
done
if [ "${WITH_PROBE_STUDY:-0}" = 1 ]; then  # the README's probe claims: check, 2,048 samples, the paper's shared probe
  pdejepa probe check --checkpoint "$CKPT"
  for c in ke-tracking latent-tracking; do
    evaluate --checkpoint "$CKPT" --controller $c --samples 2048 --seeds 0-9 --out $OUT/samples-2048/$c --no-plots
    summary $OUT/samples-2048/$c
  done
  pdejepa compare $OUT/samples-2048/ke-tracking $OUT/samples-2048/latent-tracking
  SHARED=$OUT/checkpoint-shared-probe  # a copy of the checkpoint with the paper's single shared probe
  rm -rf "$SHARED" && cp -r "$CKPT" "$SHARED" && rm -f "$SHARED"/probe-*
  pdejepa probe fit --checkpoint "$SHARED" --data "$DATA" --shared
  evaluate --checkpoint "$SHARED" --controller ke-tracking --seeds 0-9 --out $OUT/shared/ke-tracking --no-plots
  summary $OUT/shared/ke-tracking
  pdejepa compare $OUT/shared/ke-tracking $OUT/quickstart/latent-tracking
  evaluate --checkpoint "$SHARED" --controller ke-reward --seeds 0-49 --optimum $OUT/optimal-50 \
    --out $OUT/shared/ke-reward-50 --no-plots; summary $OUT/shared/ke-reward-50
  evaluate --checkpoint "$SHARED" --controller ke-regulate --seeds 0-9 --out $OUT/shared/ke-regulate --no-plots
  summary $OUT/shared/ke-regulate
  for sig in A B C; do
    evaluate --checkpoint "$SHARED" --controller ke-aperiodic --target $sig --seeds 0-9 \
      --out $OUT/shared/$sig-ke-aperiodic --no-plots; summary $OUT/shared/$sig-ke-aperiodic
  done
fi
