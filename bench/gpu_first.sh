#!/usr/bin/env bash
# One device call: throughput bench (TF32 vs full fp32 matmuls) then an h1_flat training run.
set -u
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > $OUT/gpu.txt
python3 bench/throughput.py --env h1_flat --num-envs 4096 --no-train --out $OUT/bench_4096.json 2>&1 | grep -v -i warp
python3 bench/throughput.py --env h1_flat --num-envs 8192 --precision default highest --out $OUT/bench_8192.json 2>&1 | grep -v -i warp
export JAX_DEFAULT_MATMUL_PRECISION=highest
python3 train.py --env h1_flat --run-dir $OUT/run run.max_minutes=${TRAIN_MIN:-4} run.checkpoint_every=1000 2>&1 | grep -v -i warp | tr '\r' '\n' | awk 'NR%10==0 || /error|Error|{|}|policy/' | tail -40
rm -rf $OUT/run/checkpoints $OUT/run/tb
