#!/usr/bin/env bash
# Every number of the README's transport section (issue 12), in one script:
#   bash scripts/transport_results.sh [CHECKPOINT]
# With the committed checkpoint (default) it fits nothing that is already there and trains no
# RL policy that is committed; REDO=1 retrains the world model (pdejepa train --preset
# transport-cpu, ~45 min on 2 cores), refits its probes and retrains PPO (1e6 steps, ~16 min) and
# SAC (3e4 steps). Tuning used seeds 100..109 only (docs/transport_control.md); the table is on
# seeds 0..49, the Gym notebook's 50 episodes.
set -euo pipefail
CKPT=${1:-src/pdejepa/checkpoints/transport-cpu}
DATA=data/transport1d-paper.h5
OUT=out/transport
SEEDS=0-49
CK=src/pdejepa/checkpoints
[ -f "$DATA" ] || pdejepa data generate --problem transport1d --preset paper --out "$DATA"
if [ "${REDO:-0}" = 1 ]; then
  pdejepa train --preset transport-cpu --out runs/transport-cpu --no-progress
  CKPT=runs/transport-cpu/latest
  pdejepa rl train --problem transport1d --algo ppo --timesteps 1e6 --seed 0 --out runs/transport-ppo
  pdejepa rl train --problem transport1d --algo sac --timesteps 3e4 --seed 0 --out runs/transport-sac
  CK=runs; PPO=runs/transport-ppo; SAC=runs/transport-sac
else
  PPO=$CK/transport-ppo; SAC=$CK/transport-sac
fi
for obs in l2 mean field; do
  [ -f "$CKPT/probe-$obs.json" ] || pdejepa probe fit --checkpoint "$CKPT" --data "$DATA" --observable $obs --horizon 12
done
evaluate() { pdejepa evaluate --problem transport1d --force --no-plots "$@"; }
summary() { python - "$@" <<'PY'
import json, sys
for d in sys.argv[1:]:
    s = json.load(open(d + "/results.json"))["summary"]
    keys = ["native_reward", "final_l2", "action_total_variation", "mean_relative_error", "steady_action"]
    print(d, {k: (round(s[k]["mean"], 3), round(s[k]["ci95"] or 0, 3)) for k in keys if k in s},
          "ms/episode-step", round(s["plan_ms_per_episode_step"], 1))
PY
}
# task 1: the Gym's stabilisation, 50 seeded episodes
evaluate --controller backstepping --seeds $SEEDS --out $OUT/backstepping
evaluate --controller constant-0 --seeds $SEEDS --out $OUT/zero
evaluate --controller ppo --checkpoint "$PPO" --seeds $SEEDS --out $OUT/ppo
evaluate --controller sac --checkpoint "$SAC" --seeds $SEEDS --out $OUT/sac
evaluate --controller true-mppi --seeds $SEEDS --out $OUT/true-mppi
evaluate --controller stabilise-l2 --checkpoint "$CKPT" --seeds $SEEDS --out $OUT/jepa-l2
evaluate --controller stabilise-latent --checkpoint "$CKPT" --seeds $SEEDS --out $OUT/jepa-latent
evaluate --controller stabilise-field --checkpoint "$CKPT" --seeds $SEEDS --out $OUT/jepa-field
summary $OUT/backstepping $OUT/zero $OUT/ppo $OUT/sac $OUT/true-mppi $OUT/jepa-l2 $OUT/jepa-latent $OUT/jepa-field
pdejepa compare $OUT/jepa-l2 $OUT/ppo | python -c "
import json, sys; c = json.load(sys.stdin)['native_reward']
print('JEPA l2 vs PPO: reward difference', round(c['mean_difference'], 3), '+-', round(c['ci95'], 3), 'wins', c['a_wins'], 'of', c['a_wins'] + c['b_wins'] + c['ties'])"
# the horizon, on the tuning seeds (the latent cost needs no per-step probe)
for h in 5 10 15; do
  evaluate --controller stabilise-latent --checkpoint "$CKPT" --seeds 100-109 --horizon $h --out $OUT/horizon-$h
done
summary $OUT/horizon-5 $OUT/horizon-10 $OUT/horizon-15
# task 2c: the Gym's task under 15% measurement noise and 25% missing nodes
evaluate --controller stabilise-l2 --checkpoint "$CKPT" --seeds $SEEDS --noise 15 --out $OUT/jepa-l2-noise15
evaluate --controller stabilise-l2 --checkpoint "$CKPT" --seeds $SEEDS --missing 25 --out $OUT/jepa-l2-missing25
summary $OUT/jepa-l2-noise15 $OUT/jepa-l2-missing25
# task 2a: regulate the spatial mean to 2 (equilibrium boundary value U* below)
evaluate --controller mean-regulate --checkpoint "$CKPT" --seeds $SEEDS --out $OUT/mean-regulate
summary $OUT/mean-regulate
python -c "from pdejepa.envs.transport1d import equilibrium_action; print('U* for mean 2:', equilibrium_action(2.0))"
# task 2b: moving profiles track:100..104 (held out; track:0, 1 tuned on seeds 100..104), seeds 0..9 each
TRACKS="100 101 102 103 104"
for k in $TRACKS; do
  evaluate --controller replay --target track:$k --seeds 0-9 --out $OUT/track/replay-$k
  evaluate --controller true-mppi --point track-field --target track:$k --seeds 0-9 --out $OUT/track/true-mppi-$k
  evaluate --controller track-latent --checkpoint "$CKPT" --target track:$k --seeds 0-9 --out $OUT/track/track-latent-$k
  evaluate --controller track-field --checkpoint "$CKPT" --target track:$k --seeds 0-9 --out $OUT/track/track-field-$k
done
python - $OUT/track "$TRACKS" <<'PY'
import json, sys
import numpy as np
from pdejepa.stats import paired, t_interval
root, tracks = sys.argv[1], sys.argv[2].split()
late = {}
for c in ("replay", "true-mppi", "track-latent", "track-field"):
    late[c] = np.concatenate([[e["late_field_rmse"] for e in json.load(open(f"{root}/{c}-{k}/results.json"))["episodes"]]
                              for k in tracks])
    m, ci = t_interval(late[c])
    print(f"{c}: late profile RMSE {m:.3f} +- {ci:.3f} ({len(late[c])} episodes)")
for other in ("track-latent", "replay"):
    p = paired(late["track-field"], late[other], higher_is_better=False)
    print(f"track-field - {other}: {p.mean:+.3f} +- {p.ci95:.3f}, track-field better in {p.a_wins} of {p.n}")
PY
