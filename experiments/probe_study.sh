#!/usr/bin/env bash
# The README's probe claims beyond the paper's artifacts, for the committed cpu checkpoint: the
# probe's error along the linear replay, 2,048 MPPI candidates, and the paper's single shared probe.
#   bash experiments/probe_study.sh [CHECKPOINT] [DATA] [REPRODUCTION]
# Needs the paper corpus (pdejepa data generate --preset paper --out data/paper.h5) and a
# reproduction's runs to compare against (default out/reproduce: `pdejepa reproduce --precision fp32
# --only linear`, whose optimum and latent-L2 run it reuses). fp32, as the README's numbers.
set -euo pipefail
CKPT=${1:-src/pdejepa/checkpoints/cpu}
DATA=${2:-data/paper.h5}
RUNS=${3:-out/reproduce}/runs
OUT=out/probe-study
evaluate() { pdejepa evaluate --force --no-plots --precision fp32 --untuned "$@"; }  # registered settings, as measured
summary() { python -c "
import json, sys; s = json.load(open('$1/results.json'))['summary']
print('$1', {k: round(s[k]['mean'], 5) for k in ('native_reward', 'late_field_rmse', 'regret_to_optimum',
      'ke_relative_error', 'steady_action') if k in s})"; }
pdejepa probe check --checkpoint "$CKPT"
for c in ke-tracking latent-tracking; do
  evaluate --checkpoint "$CKPT" --controller $c --samples 2048 --seeds 0-9 --out $OUT/samples-2048/$c
  summary $OUT/samples-2048/$c
done
pdejepa compare $OUT/samples-2048/ke-tracking $OUT/samples-2048/latent-tracking
SHARED=$OUT/checkpoint-shared-probe  # a copy of the checkpoint with the paper's single shared probe
rm -rf "$SHARED" && cp -r "$CKPT" "$SHARED" && rm -f "$SHARED"/probe-*
pdejepa probe fit --checkpoint "$SHARED" --data "$DATA" --shared
evaluate --checkpoint "$SHARED" --controller ke-tracking --seeds 0-9 --out $OUT/shared/ke-tracking
summary $OUT/shared/ke-tracking
pdejepa compare $OUT/shared/ke-tracking "$RUNS/latent-tracking-10"
evaluate --checkpoint "$SHARED" --controller ke-reward --seeds 0-49 --optimum "$RUNS/optimal-50" --out $OUT/shared/ke-reward-50
summary $OUT/shared/ke-reward-50
evaluate --checkpoint "$SHARED" --controller ke-regulate --seeds 0-9 --out $OUT/shared/ke-regulate
summary $OUT/shared/ke-regulate
for sig in A B C; do
  evaluate --checkpoint "$SHARED" --controller ke-aperiodic --target $sig --seeds 0-9 --out $OUT/shared/$sig-ke-aperiodic
  summary $OUT/shared/$sig-ke-aperiodic
done
