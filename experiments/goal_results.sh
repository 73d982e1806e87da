#!/usr/bin/env bash
# Every number of docs/planning.md's "Goals beyond one scalar: measured", for the committed
# cpu checkpoint, in one script:
#   bash experiments/goal_results.sh [CHECKPOINT] [DATA]
# Needs the paper corpus (pdejepa data generate --preset paper --out data/paper.h5) for the
# readout fits (skipped when the checkpoint already holds them). PRECISION=auto (the default
# here) plans in bf16 on CPUs with AMX-BF16; every comparison below reruns both planners in the
# same precision on the same seeds. WITH_SCREEN=1 first reruns the weight screens (seeds >= 100,
# tuning targets random:K with K < 100), which chose the operating points' weights.
set -euo pipefail
CKPT=${1:-src/pdejepa/checkpoints/cpu}
DATA=${2:-data/paper.h5}
OUT=out/goals
export PRECISION=${PRECISION:-auto}
MIX=noise:0.05-0.15,missing:0.05-0.25
# the operating points' registered settings, as docs/planning.md's tables were measured (UNTUNED= plans
# with the checkpoint's tuned points instead: pdejepa tune)
UNTUNED=${UNTUNED---untuned}
evaluate() { pdejepa evaluate --force --no-plots --precision "$PRECISION" --checkpoint "$CKPT" $UNTUNED "$@"; }
late() { python - "$@" <<'PY'
import json, sys
for d in sys.argv[1:]:
    s = json.load(open(d + "/results.json"))["summary"]
    keys = ["native_reward", "late_field_rmse", "regret_to_optimum", "ke_relative_error", "steady_action",
            "steady_field_rmse"]
    print(d, {k: round(s[k]["mean"], 5) for k in keys if k in s}, "ms/episode-step", round(s["plan_ms_per_episode_step"], 1))
PY
}
wins() { pdejepa compare "$1" "$2" | python -c "
import json, sys; c = json.load(sys.stdin)['late_field_rmse']
print('$1 vs $2: late field RMSE difference', round(c['mean_difference'], 5), '+-', round(c['ci95'] or 0, 5),
      'wins', c['a_wins'], 'of', c['a_wins'] + c['b_wins'] + c['ties'])"; }

# readouts: the clean field readout, and the corruption-fitted KE probe and field readout
[ -f "$CKPT/probe-ke.json" ] || pdejepa probe fit --checkpoint "$CKPT" --data "$DATA"
[ -f "$CKPT/probe-field.json" ] || pdejepa probe fit --checkpoint "$CKPT" --data "$DATA" --observable field
# the robust KE probe on 1,800 train trajectories (a third each clean, noisy, masked): with the
# default 600, KE regulation at 25% missing pixels erred 4.7% (steady action 2.444) on seeds
# 100..103; with 1,800, 3.3% (2.468)
[ -f "$CKPT/probe-ke-robust.json" ] || \
  pdejepa probe fit --checkpoint "$CKPT" --data "$DATA" --corruption $MIX --max-trajectories 1800
[ -f "$CKPT/probe-field-robust.json" ] || \
  pdejepa probe fit --checkpoint "$CKPT" --data "$DATA" --observable field --corruption $MIX
pdejepa probe figure --checkpoint "$CKPT" --out docs/figures/decoded_fields.png --force  # the docs' figure, redrawn

if [ "${WITH_SCREEN:-0}" = 1 ]; then  # tuning: seeds >= 100 and goals random:K, K < 100; never the reported ones
  S=$OUT/screen
  for w in 1 4 16; do  # field-tracking's weight
    evaluate --controller latent-mppi --cost "field:$w" --seeds 100-104 --out $S/field-$w; late $S/field-$w
    for k in 0 1; do
      evaluate --controller latent-mppi --cost "field:$w" --target random:$k --seeds 100-104 --out $S/field-$w-r$k
      late $S/field-$w-r$k
    done
  done
  for c in "field:4 + latent:0.5" "field:8 + smooth:0.05"; do  # no better than field:4
    evaluate --controller latent-mppi --cost "$c" --seeds 100-104 --out "$S/t-$c"; late "$S/t-$c"
  done
  # the sampling spread (sigma) with the weight: field:32 with sigma 0.2 is field-tracking
  for c in "field:4|0.6" "field:4|0.4" "field:4|0.3" "field:4|0.2" "field:4|0.15" "field:8|0.2" "field:16|0.4" \
           "field:16|0.3" "field:16|0.25" "field:16|0.2" "field:16|0.15" "field:16 + smooth:0.02|0.2" "field:32|0.2" \
           "field:64|0.3" "field:64|0.2"; do  # cost|sigma
    cost=${c%|*}; sigma=${c#*|}
    for tgt in linear random:0 random:1; do
      evaluate --controller latent-mppi --cost "$cost" --sigma "$sigma" --target $tgt --seeds 100-104 \
        --out "$S/$cost-sigma$sigma-$tgt"; late "$S/$cost-sigma$sigma-$tgt"
    done
  done
  evaluate --controller replay --seeds 100-104 --out $S/replay; late $S/replay
  for T in 0.03 0.1 0.3; do  # the reward cost's temperature
    evaluate --controller latent-mppi --cost reward --temperature $T --seeds 100-104 --out $S/reward-$T; late $S/reward-$T
  done
  for sg in 0.2 0.3 0.6 0.8 1.0; do  # and its sigma, from the Gym's initial states and from rest
    evaluate --controller latent-mppi --cost reward --sigma $sg --seeds 100-104 --out $S/reward-sigma$sg
    evaluate --controller latent-mppi --cost reward --sigma $sg --zero-initial --seeds 100-104 --out $S/reward-sigma$sg-zero
    late $S/reward-sigma$sg $S/reward-sigma$sg-zero
  done
  for c in "field:4@5 + action:0.01" "field:16@5 + action:0.01" "field:16@5" "field:16@5 + smooth:0.05" \
           "field:64@5 + smooth:0.05"; do  # field-regulate (an action term pulls the lid towards 2)
    evaluate --controller latent-mppi --cost "$c" --fixed --target constant:2.5 --seeds 100-103 --noise 10 \
      --readout robust --out "$S/regulate-$c"; late "$S/regulate-$c"
  done
fi

# tracking: the linear target (seeds 0..9) and A/B/C, against today's two planners, same seeds
for c in field-tracking latent-tracking ke-tracking; do
  evaluate --controller $c --seeds 0-9 --out $OUT/linear/$c; late $OUT/linear/$c
done
wins $OUT/linear/field-tracking $OUT/linear/latent-tracking
wins $OUT/linear/field-tracking $OUT/linear/ke-tracking
for sig in A B C; do
  for c in field-tracking ke-aperiodic latent-tracking; do
    evaluate --controller $c --target $sig --seeds 0-9 --out $OUT/$sig/$c; late $OUT/$sig/$c
  done
  wins $OUT/$sig/field-tracking $OUT/$sig/ke-aperiodic
done

# unseen goals: random:100..109, seeds 0..2 each, all three interfaces side by side
pdejepa data audit "$DATA" --schedule random:100-109
for k in $(seq 100 109); do
  for c in field-tracking ke-aperiodic latent-tracking; do
    evaluate --controller $c --target random:$k --seeds 0-2 --out $OUT/random-$k/$c
  done
done
python - $OUT <<'PY'
import json, sys
import numpy as np
out = sys.argv[1]
ctrl = ["field-tracking", "ke-aperiodic", "latent-tracking"]
late = {c: [] for c in ctrl}
for k in range(100, 110):
    for c in ctrl:
        late[c] += [e["late_field_rmse"] for e in json.load(open(f"{out}/random-{k}/{c}/results.json"))["episodes"]]
late = {c: np.array(v) for c, v in late.items()}
print("unseen random:100..109 x seeds 0..2, pooled late field RMSE:", {c: round(float(v.mean()), 5) for c, v in late.items()})
for c in ctrl[1:]:
    print(f"field-tracking beats {c} in", int((late["field-tracking"] < late[c]).sum()), "of", len(late[c]))
best = np.argmin(np.stack([late[c] for c in ctrl]), axis=0)
print("best interface per episode:", {c: int((best == i).sum()) for i, c in enumerate(ctrl)})
PY

# the native reward with the `reward` cost: regret to the optimum, seeds 0..49; zero initial state
[ -f out/optimal-50/results.json ] || pdejepa evaluate --controller optimal --seeds 0-49 --out out/optimal-50 --no-plots
evaluate --controller field-reward --seeds 0-49 --optimum out/optimal-50 --out $OUT/field-reward-50; late $OUT/field-reward-50
evaluate --controller field-reward --zero-initial --seeds 0-9 --out $OUT/field-reward-zero; late $OUT/field-reward-zero

# corruption grid: KE regulation and fixed-field stabilisation, clean- and corruption-fitted readouts
for cell in "--noise 5" "--noise 10" "--noise 15" "--missing 5" "--missing 15" "--missing 25"; do
  name=$(echo "$cell" | tr -d ' -')
  for readout in clean robust; do
    evaluate --controller ke-regulate $cell --readout $readout --seeds 0-9 --out $OUT/corrupt/$name/ke-$readout
    evaluate --controller field-regulate $cell --readout $readout --seeds 0-9 --out $OUT/corrupt/$name/field-$readout
  done
  evaluate --controller latent-regulate $cell --seeds 0-9 --out $OUT/corrupt/$name/latent
  late $OUT/corrupt/$name/*
done
