#!/usr/bin/env bash
# Train the cavity's PPO and SAC baselines under both initial-state protocols into the committed
# checkpoints (what `pdejepa reproduce --retrain-rl` runs; one core each, one after another).
#   bash experiments/rl_baselines.sh [OUT_DIR] [SAC_TIMESTEPS]
# PPO gets the Gym's 2e5 timesteps; SAC's default 1e4 is cut to fit this 2-core machine
# (stable-baselines3's SAC runs ~60 s per 1,000 cavity steps here; the Gym's budget is 2e5).
set -euo pipefail
OUT=${1:-src/pdejepa/checkpoints/rl}
SAC_STEPS=${2:-1e4}
export OMP_NUM_THREADS=1
for initial in zero gym-seeded; do  # each policy trained into a new folder, then put in place of the old
  for algo in ppo sac; do
    new="$OUT/.$algo-$initial.new"
    rm -rf "$new"
    pdejepa rl train --algo "$algo" --initial "$initial" $([ "$algo" = sac ] && echo --timesteps "$SAC_STEPS") \
      --out "$new"
    rm -rf "$OUT/$algo-$initial" && mv "$new" "$OUT/$algo-$initial"
  done
done
