#!/usr/bin/env bash
# What leg collisions cost: raw env steps/s of a rough task with each choice of the robot's
# collider sets (env.physics.colliders), at one batch size, in one process per choice,
# written as JSON lines to $OUT/colliders.jsonl (or ./colliders.jsonl).
#   ENV=h1_rough SETS="none knees,shins knees,shins,thighs" bash bench/colliders.sh
# TRAIN_SETS: the choices that also get the training rate (its compile costs ~30 s each).
set -u
out=${OUT:-.}/colliders.jsonl; n=${NUM_ENVS:-8192}
for sets in ${SETS:-none}; do
  value=$([ "$sets" = none ] && echo "" || echo "$sets")
  extra=--no-train
  for t in ${TRAIN_SETS:-}; do [ "$t" = "$sets" ] && extra=""; done
  python3 bench/throughput.py --env ${ENV:-h1_rough} --num-envs $n $extra \
    "env.physics.colliders=($value)" 2>&1 | grep '^{' \
    | python3 -c "import json,sys; [print(json.dumps({**json.loads(l), 'colliders': '$sets'})) for l in sys.stdin]" \
    | tee -a $out
done
