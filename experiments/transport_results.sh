#!/usr/bin/env bash
# Every number of docs/transport_control.md, in one script:
#   bash experiments/transport_results.sh [PART ...]      PART: tune task1 horizon stride select refit task2a task2b task2c
#   (default all but select and refit)
# CKPT=DIR picks the world model (default the committed one). With it the script fits no readout
# that is already there and trains no RL policy that is committed; REDO=1 retrains the world model
# (pdejepa train --preset transport-cpu, ~21 min on 2 cores), its readouts, PPO (1e6 steps) and SAC
# (3e4 steps). Tuning used seeds 100..109 and track:0, track:1 only (docs/transport_control.md);
# task 1 is on seeds 0..49, the Gym notebook's 50 episodes; tasks 2a-2c on fewer (below).
set -euo pipefail
CKPT=${CKPT:-src/pdejepa/checkpoints/transport-cpu}
DATA=data/transport1d-paper.h5
OUT=out/transport
SEEDS=0-49
CK=src/pdejepa/checkpoints
PARTS=${*:-tune task1 horizon stride task2a task2b task2c}  # select: ~25 min of training per seed
[ -f "$DATA" ] || pdejepa data generate --problem transport1d --preset paper --out "$DATA"
if [ "${REDO:-0}" = 1 ]; then
  pdejepa train --preset transport-cpu --out runs/transport-cpu --no-progress
  CKPT=runs/transport-cpu/latest
  pdejepa rl train --problem transport1d --algo ppo --timesteps 1e6 --seed 0 --out runs/transport-ppo
  pdejepa rl train --problem transport1d --algo sac --timesteps 3e4 --seed 0 --out runs/transport-sac
  PPO=runs/transport-ppo; SAC=runs/transport-sac
else
  PPO=$CK/transport-ppo; SAC=$CK/transport-sac
fi
fit() {  # fit CHECKPOINT OBSERVABLE HORIZON: a per-step readout, unless there
  [ -f "$1/probe-$2.json" ] || pdejepa probe fit --checkpoint "$1" --data "$DATA" --observable "$2" --horizon "$3"
}
for obs in l2 mean field; do fit "$CKPT" $obs 5; done  # per step over the points' H = 5 latent steps
evaluate() { pdejepa evaluate --problem transport1d --force --no-plots "$@"; }
summary() { python - "$@" <<'PY'
import json, sys
for d in sys.argv[1:]:
    r = json.load(open(d + "/results.json"))
    s = r["summary"]
    keys = ["native_reward", "final_l2", "late_field_rmse", "action_total_variation", "mean_relative_error",
            "steady_action"]
    bonus = sum(e["final_l2"] < 20 for e in r["episodes"])  # the terminal bonus's condition
    print(d, {k: (round(s[k]["mean"], 3), round(s[k]["ci95"] or 0, 3)) for k in keys if k in s},
          f"final ||u|| < 20 in {bonus}/{len(r['episodes'])}", "ms/episode-step",
          round(s["plan_ms_per_episode_step"], 1), r["precision"], r["mppi_samples"])
PY
}
versus() {  # versus A B: paired reward difference and wins
  pdejepa compare "$1" "$2" | python -c "
import json, sys; c = json.load(sys.stdin)['native_reward']
print('$1 vs $2: reward difference', round(c['mean_difference'], 3), '+-', round(c['ci95'], 3), 'wins', c['a_wins'], 'of', c['a_wins'] + c['b_wins'] + c['ties'])"
}
JEPA="stabilise-field stabilise-l2 stabilise-latent"
for part in $PARTS; do case $part in
tune)  # the three interfaces on the tuning seeds
  for c in $JEPA; do evaluate --controller $c --checkpoint "$CKPT" --seeds 100-109 --out $OUT/tune/$c; done
  summary $OUT/tune/stabilise-field $OUT/tune/stabilise-l2 $OUT/tune/stabilise-latent ;;
task1)  # the Gym's stabilisation, 50 seeded episodes
  evaluate --controller backstepping --seeds $SEEDS --out $OUT/backstepping
  evaluate --controller constant-0 --seeds $SEEDS --out $OUT/zero
  evaluate --controller optimal --seeds $SEEDS --out $OUT/optimal
  evaluate --controller ppo --checkpoint "$PPO" --seeds $SEEDS --out $OUT/ppo
  evaluate --controller sac --checkpoint "$SAC" --seeds $SEEDS --out $OUT/sac
  evaluate --controller true-mppi --seeds $SEEDS --out $OUT/true-mppi
  for c in ${TASK1_JEPA:-$JEPA}; do evaluate --controller $c --checkpoint "$CKPT" --seeds $SEEDS --out $OUT/jepa-$c; done
  summary $OUT/backstepping $OUT/zero $OUT/optimal $OUT/ppo $OUT/sac $OUT/true-mppi $OUT/jepa-*
  for c in ${TASK1_JEPA:-$JEPA}; do versus $OUT/jepa-$c $OUT/ppo; versus $OUT/jepa-$c $OUT/backstepping; done ;;
horizon)  # H = 3, 5, 6, 8 latent steps (6, 10, 12, 16 control steps) on the tuning seeds, the field
  # readout fitted per step for each H
  for h in 3 5 6 8; do
    mkdir -p $OUT/ckpt-h$h && cp "$CKPT"/meta.json "$CKPT"/model.safetensors $OUT/ckpt-h$h/
    fit $OUT/ckpt-h$h field $h
    evaluate --controller stabilise-field --checkpoint $OUT/ckpt-h$h --seeds 100-109 --horizon $h --out $OUT/horizon-$h
  done
  summary $OUT/horizon-3 $OUT/horizon-5 $OUT/horizon-6 $OUT/horizon-8 ;;
stride)  # the latent stride: the preset trained at strides 1, 3 and 5 (training horizon ~15 control
  # steps), each planned at horizons around the 10-step delay, on the tuning seeds
  for spec in "1 15 5 10 12 15" "3 5 3 4 5" "5 5 2 3 4"; do
    set -- $spec; s=$1; th=$2; shift 2
    run=runs/transport-cpu-s$s
    [ -f $run/latest/model.safetensors ] || pdejepa train --preset transport-cpu --set model.stride=$s horizon=$th \
      --out $run --no-progress
    for h in "$@"; do
      mkdir -p $OUT/ckpt-s$s-h$h && cp $run/latest/meta.json $run/latest/model.safetensors $OUT/ckpt-s$s-h$h/
      fit $OUT/ckpt-s$s-h$h field $h
      evaluate --controller stabilise-field --checkpoint $OUT/ckpt-s$s-h$h --seeds 100-109 --horizon $h \
        --out $OUT/stride$s-h$h
    done
  done
  summary $OUT/stride1-h* $OUT/stride3-h* $OUT/stride5-h* ;;
select)  # model selection by control: the preset trained with seeds ${SELECT_SEEDS:-0 1} (seed 0: the
  # committed run), each run's periodic checkpoints (steps 3,000, 4,000, 5,000) with their own field
  # readouts, stabilise-field at H = ${SELECT_H:-5} on the tuning seeds 100..149 (never the reported 0..49)
  H=${SELECT_H:-5}
  for s in ${SELECT_SEEDS:-0 1}; do
    run=runs/transport-cpu-s2; [ "$s" = 0 ] || run=runs/transport-cpu-s2-seed$s
    [ -f $run/latest/model.safetensors ] || pdejepa train --preset transport-cpu --set seed=$s --out $run --no-progress
    for k in 3 4 5; do
      c=$OUT/select/seed$s-step$k-h$H; mkdir -p $c
      cp $run/step_000${k}000/meta.json $run/step_000${k}000/model.safetensors $c/
      fit $c field $H
      evaluate --controller stabilise-field --checkpoint $c --horizon $H --seeds 100-149 \
        --out $OUT/select/tune-seed$s-step$k-h$H
    done
  done
  summary $OUT/select/tune-*-h$H ;;
refit)  # the refitted predictor (docs/transport_control.md): the committed transport-cpu-refit at H = 10
  # latent steps on the tuning and the reported seeds, clean and corrupted (task 2c); REDO=1 rebuilds it: the preset without the final
  # LayerNorm, inputs /10 (~27 min), its predictor refitted on branch windows, half of them open loop,
  # and its field readout fitted on corpus rollouts and fresh branch windows, four times over (~20-40 min each)
  R=$CK/transport-cpu-refit
  if [ "${REDO:-0}" = 1 ]; then
    base=runs/transport-cpu-nofn R=runs/transport-cpu-refit
    [ -f $base/latest/model.safetensors ] || pdejepa train --preset transport-cpu --out $base --no-progress \
      --set model.final_norm=false model.field_transform=linear model.field_scale=10
    src=$base  # four refits of 8,000 steps, each from the last, on fresh branch windows (seeds 0, 2, 3, 6);
    for s in 0 2 3 6; do  # the fourth also on first-plan windows (a quarter of its branches)
      early=""; [ $s = 6 ] && early="--branch-early 0.25"
      python experiments/predictor_refit.py $src $R-seed$s --steps 8000 --horizon 10 --branches 60000 \
        --branch-open-loop 0.5 --branch-sigma 8 --readout-branches 20000 --seed $s $early
      src=$R-seed$s
    done
    R=$src
  fi
  fit $R field 10  # (the refit wrote it: kept)
  # the cost scores the steps from the 4th on (the boundary value reaches x = 0 after 5), each episode's
  # cold first plan refines 10 times, T 100, σ 1.5: all chosen on 100..149; UNIFORM: before
  RP=(--controller stabilise-field --checkpoint $R --horizon 10 --temperature 100 --sigma 1.5
      --cost "field:10@4-10 + effort:1" --first-iterations 10)
  UNIFORM=(--controller stabilise-field --checkpoint $R --horizon 10 --temperature 30 --sigma 1.5)
  evaluate "${RP[@]}" --seeds 100-149 --out $OUT/refit-h10-tune
  evaluate "${RP[@]}" --seeds $SEEDS --out $OUT/refit-h10
  evaluate "${UNIFORM[@]}" --seeds $SEEDS --out $OUT/refit-h10-uniform  # the point's own cost, 3 iterations everywhere
  python experiments/transport_variants.py exact-stride 2 --horizon 10 --temperature 100 --sigma 1.5 \
    --cost "field:10@4-10 + effort:1" --first-iterations 10 --seeds $SEEDS --out $OUT/exact-stride2-h10  # a perfect model
  evaluate "${RP[@]}" --seeds $SEEDS --noise 15 --out $OUT/refit-h10-noise15  # task 2c with the refitted model
  evaluate "${RP[@]}" --seeds $SEEDS --missing 25 --out $OUT/refit-h10-missing25
  evaluate "${RP[@]}" --seeds $SEEDS --missing 25 --fill --out $OUT/refit-h10-missing25-fill  # hidden nodes interpolated
  for f in "" --fill; do  # PPO through the same sensor, as it is and filled
    evaluate --controller ppo --checkpoint "$PPO" --seeds $SEEDS --missing 25 $f --out $OUT/ppo-missing25${f:+-fill}
  done
  [ -f $OUT/ppo/results.json ] || evaluate --controller ppo --checkpoint "$PPO" --seeds $SEEDS --out $OUT/ppo
  [ -f $OUT/backstepping/results.json ] || evaluate --controller backstepping --seeds $SEEDS --out $OUT/backstepping
  summary $OUT/refit-h10-tune $OUT/refit-h10 $OUT/refit-h10-uniform $OUT/exact-stride2-h10 $OUT/refit-h10-noise15 \
    $OUT/refit-h10-missing25 $OUT/refit-h10-missing25-fill $OUT/ppo-missing25 $OUT/ppo-missing25-fill
  versus $OUT/refit-h10 $OUT/ppo
  versus $OUT/refit-h10-missing25-fill $OUT/ppo-missing25-fill
  versus $OUT/refit-h10 $OUT/backstepping
  versus $OUT/refit-h10 $OUT/refit-h10-uniform
  # task 2a: the mean at 2 and a steady profile (steady's weight chosen on seeds 100..119); 2b: the point as it is
  fit $R mean 10
  evaluate --controller mean-regulate --checkpoint $R --horizon 10 --cost "mean:1 + steady:0.3 + smooth:0.01" \
    --seeds 0-19 --out $OUT/refit-mean-regulate
  evaluate --controller true-mppi --point mean-regulate --cost "mean:1 + steady:0.3 + smooth:0.01" --seeds 0-19 \
    --out $OUT/true-mppi-mean-regulate
  # integral action (offset-free regulation), its gain chosen on seeds 100..119
  evaluate --controller mean-regulate --checkpoint $R --horizon 10 --cost "mean:1 + steady:0.3 + smooth:0.01" \
    --integral 0.2 --seeds 0-19 --out $OUT/refit-mean-regulate-integral
  evaluate --controller true-mppi --point mean-regulate --cost "mean:1 + steady:0.3 + smooth:0.01" --integral 0.2 \
    --seeds 0-19 --out $OUT/true-mppi-mean-regulate-integral
  summary $OUT/refit-mean-regulate $OUT/true-mppi-mean-regulate $OUT/refit-mean-regulate-integral \
    $OUT/true-mppi-mean-regulate-integral
  for k in 100 101; do
    evaluate --controller track-field --checkpoint $R --horizon 10 --target track:$k --seeds 0-4 --out $OUT/track/refit-track-field-$k
    summary $OUT/track/refit-track-field-$k
  done ;;
task2a)  # regulate the spatial mean to 2 (equilibrium boundary value U* below)
  evaluate --controller mean-regulate --checkpoint "$CKPT" --seeds 0-19 --out $OUT/mean-regulate
  summary $OUT/mean-regulate
  python -c "from pdejepa.problems.transport1d.solver import equilibrium_action; print('U* for mean 2:', equilibrium_action(2.0))" ;;
task2b)  # moving profiles track:100, track:101 (held out), seeds 0..4 each
  for k in 100 101; do
    evaluate --controller replay --target track:$k --seeds 0-4 --out $OUT/track/replay-$k
    evaluate --controller true-mppi --point track-field --target track:$k --seeds 0-4 --out $OUT/track/true-mppi-$k
    for c in track-latent track-field; do
      evaluate --controller $c --checkpoint "$CKPT" --target track:$k --seeds 0-4 --out $OUT/track/$c-$k
    done
    summary $OUT/track/replay-$k $OUT/track/true-mppi-$k $OUT/track/track-latent-$k $OUT/track/track-field-$k
  done ;;
task2c)  # the Gym's task under 15% measurement noise and 25% missing nodes, task 1's 50 episodes
  evaluate --controller stabilise-field --checkpoint "$CKPT" --seeds $SEEDS --noise 15 --out $OUT/jepa-field-noise15
  evaluate --controller stabilise-field --checkpoint "$CKPT" --seeds $SEEDS --missing 25 --out $OUT/jepa-field-missing25
  # the robust field readout, fitted on latents of corrupted measurements too
  [ -f "$CKPT/probe-field-robust.json" ] || pdejepa probe fit --checkpoint "$CKPT" --data "$DATA" --observable field \
    --horizon 5 --corruption noise:0.05-0.15,missing:0.05-0.25
  evaluate --controller stabilise-field --checkpoint "$CKPT" --readout robust --seeds $SEEDS --noise 15 \
    --out $OUT/jepa-field-robust-noise15
  evaluate --controller stabilise-field --checkpoint "$CKPT" --readout robust --seeds $SEEDS --missing 25 \
    --out $OUT/jepa-field-robust-missing25
  summary $OUT/jepa-field-noise15 $OUT/jepa-field-missing25 $OUT/jepa-field-robust-noise15 $OUT/jepa-field-robust-missing25 ;;
*) echo "unknown part $part (tune task1 horizon stride select task2a task2b task2c)" >&2; exit 2 ;;
esac; done
