#!/usr/bin/env bash
# One device call that always brings its results back: everything runs against a deadline
# (BUDGET seconds from the start, default 560) and writes to $OUT.
#   TASK=h1_flat BENCH="4096 8192" TRAIN_ENVS=8192 bash bench/gpu_session.sh [overrides...]
# 1. bench/throughput.py: raw env steps/s at each BENCH size, training rate at TRAIN_ENVS, for
#    each env of BENCH_ENVS (default TASK; "h1_flat h1_rough" gives the rough/flat ratio),
#    with BENCH_ARGS added to its arguments (e.g. "--resets light placed");
# 2. train.py on TASK for the time that is left (policy.npz exported at every checkpoint);
# 3. eval.py over EVAL_EPISODES vmapped episodes, if time remains.
# Runs longer than one call: pass run.checkpoint_envs=false; the run directory comes back as
# $OUT/run.tar (the newest checkpoint, no TensorBoard events); carry it (e.g. as
# .carry/run.tar) and set RESUME_TAR=.carry/run.tar on the next call to continue it with
# train.py --resume; its compiled programs come back as $OUT/jaxcache.tar, and CACHE_TAR=FILE
# on the next call starts from them (on the same kind of card the step compiles in a fraction
# of the time).
set -u
start=$(date +%s); budget=${BUDGET:-560}; task=${TASK:-h1_flat}
left() { echo $(( start + budget - $(date +%s) )); }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > $OUT/gpu.txt
export JAX_DEFAULT_MATMUL_PRECISION=${PRECISION:-default}  # the networks only: physics is fp32
# The compile cache lives in the checkout, whose ignored files a warm device machine keeps
# between calls: with the default one (under the home folder) a resume on the same warm H200
# compiled for 323 s again (the first call: 345 s); on a CPU a cached resume compiles in a
# quarter of the time.
export JAXLOCO_COMPILATION_CACHE=${JAXLOCO_COMPILATION_CACHE:-$PWD/.jaxcache}
# A fresh machine has an empty cache: CACHE_TAR (the jaxcache.tar an earlier call brought back,
# carried e.g. as .carry/jaxcache.tar) fills it first. JAX keys each entry by the program, the
# device kind, the versions and the compile options, and those name XLA's autotuning cache,
# a folder inside the cache folder: entries written with the cache at another path miss (seen
# on the CPU with train.py), as they do on another kind of card. The archive records its path.
if [ -n "${CACHE_TAR:-}" ]; then
  mkdir -p "$JAXLOCO_COMPILATION_CACHE" && tar -xf "$CACHE_TAR" -C "$JAXLOCO_COMPILATION_CACHE" \
    && echo "compile cache: $(ls "$JAXLOCO_COMPILATION_CACHE" | wc -l) entries from $CACHE_TAR"
  was=$(cat "$JAXLOCO_COMPILATION_CACHE/PATH" 2>/dev/null)
  [ "$was" = "$JAXLOCO_COMPILATION_CACHE" ] || echo "compile cache: written at '$was', not" \
    "$JAXLOCO_COMPILATION_CACHE: its entries will miss"
fi
if [ -n "${BENCH:-}" ]; then
  timeout ${BENCH_S:-300} python3 bench/throughput.py --env ${BENCH_ENVS:-$task} \
    --num-envs $BENCH --train-envs ${TRAIN_ENVS:-8192} --train-calls 2 \
    --precision $JAX_DEFAULT_MATMUL_PRECISION ${BENCH_ARGS:-} --out $OUT/bench.json "$@" 2>&1 \
    | grep -v -i warp
  echo "bench done, $(left) s left"
fi
run=/tmp/run; eval_s=${EVAL_S:-70}
train_s=$(( $(left) - eval_s - 25 ))
# run.max_minutes counts training after the first compile. Should the compile run past
# COMPILE_S, the hard limit's SIGTERM stops train.py after the training call under way with
# a checkpoint, the export and summary.json (it is killed 30 s later if still running; before
# training starts, SIGTERM ends it at once).
minutes=$(python3 -c "print(max(0.5, ($train_s - ${COMPILE_S:-90}) / 60))")
echo "training $task for $minutes min (hard limit $train_s s)"
if [ -n "${RESUME_TAR:-}" ]; then
  rm -rf $run && tar -xf $RESUME_TAR -C /tmp && start_args="--resume $run"
else
  start_args="--env $task --run-dir $run --overwrite"  # a warm machine may keep the last one
fi
# keep FILE...: copy each existing file to $OUT/run through a temporary name (never torn).
mkdir -p $OUT/run
keep() { for f in "$@"; do [ -f "$f" ] || continue; b=${f##*/}
  cp "$f" "$OUT/run/.$b" && mv "$OUT/run/.$b" "$OUT/run/$b"; done; }
# If the device's own limit cuts the call short, the newest exported policy and the metrics
# so far are already in $OUT/run: kept every 30 s while training runs.
( while sleep 30; do keep $run/policy.npz $run/metrics.jsonl; done ) &
saver=$!
timeout --foreground -k 30 $train_s python3 train.py $start_args run.max_minutes=$minutes \
  run.checkpoint_every=${CKPT_EVERY:-100} "$@" 2>&1 | grep -v -i warp | tr '\r' '\n' \
  | awk 'NR%20==0 || /rror|{|}|policy|training|SIGTERM|stopped/' | tail -40
kill $saver 2>/dev/null; wait $saver 2>/dev/null
keep $run/*.json* $run/*.npz $run/*.png
# The archive holds what a resume reads: the newest checkpoint and the run's files (not the
# lock, whose host a new machine does not share), gzip-compressed (tar -x reads it as it is).
# Older checkpoints are left out, so a resume has no fallback should the newest fail to
# verify. Only one that can come back (files from $OUT: 16 MiB each) is kept: full
# checkpoints (run.checkpoint_envs=true) are about 1 GB at 8192 envs, so they are not tried.
newest=$(ls $run/checkpoints 2>/dev/null | grep -E '^[0-9]+$' | sort -n | tail -1)
if [ -n "$newest" ] && [ "$(du -sm --apparent-size $run/checkpoints/$newest | cut -f1)" -lt 16 ]
then
  old=(); for c in $(ls $run/checkpoints); do
    [ "$c" = "$newest" ] || old+=(--exclude "run/checkpoints/$c"); done
  if ! tar -czf $OUT/.run.tar -C /tmp --exclude run/tb --exclude run/lock \
      --exclude run/skipped_checkpoints "${old[@]}" run; then
    rm -f $OUT/.run.tar; echo "run.tar not made: tar failed"
  elif [ "$(stat -c %s $OUT/.run.tar)" -lt $(( 16 << 20 )) ]; then mv $OUT/.run.tar $OUT/run.tar
  else echo "run.tar not kept: $(stat -c %s $OUT/.run.tar) bytes, over 16 MiB"
    rm -f $OUT/.run.tar; fi
else
  echo "run.tar not made: no checkpoint under 16 MiB in $run/checkpoints"
fi
# The compiled programs come back as $OUT/jaxcache.tar for CACHE_TAR: the largest entries first
# (the training step's), as many as fit in 15 MiB (a file from $OUT may have 16).
cache=$JAXLOCO_COMPILATION_CACHE; entries=(); total=0
for f in $(ls -S "$cache" 2>/dev/null | grep -v '^PATH$'); do
  size=$(stat -c %s "$cache/$f"); [ $(( total + size )) -lt $(( 15 << 20 )) ] || continue
  entries+=("$f"); total=$(( total + size ))
done
echo "$cache" > "$cache/PATH" 2>/dev/null
if [ ${#entries[@]} -gt 0 ] && tar -cf $OUT/.jaxcache.tar -C "$cache" PATH "${entries[@]}"; then
  mv $OUT/.jaxcache.tar $OUT/jaxcache.tar
  echo "jaxcache.tar: ${#entries[@]} of $(ls "$cache" | wc -l) entries, $total bytes"
fi
echo "training done, $(left) s left"
if [ $(left) -gt 30 ] && [ -f $run/policy.npz ]; then
  timeout $(( $(left) - 10 )) python3 eval.py --env $task --policy $run/policy.npz \
    --episodes ${EVAL_EPISODES:-512} --json $OUT/run/eval.json 2>&1 | grep -v -i warp | tail -30
fi
echo "end, $(left) s left"
