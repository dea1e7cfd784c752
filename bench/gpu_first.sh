#!/usr/bin/env bash
# One device call, most valuable first (the lease may cut it short; $OUT comes back anyway):
# bench at 8192 envs (raw vs training, fp32 matmuls), an h1_flat training run, an evaluation
# of the trained policy, then the raw env rate at 4096 envs and with TF32.
set -u
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > $OUT/gpu.txt
python3 bench/throughput.py --env h1_flat --num-envs 8192 --precision highest --train-calls 2 --out $OUT/bench_8192.json 2>&1 | grep -v -i warp
timeout 150 python3 bench/throughput.py --env h1_rough --num-envs 8192 --precision highest --train-calls 2 --out $OUT/bench_rough_8192.json 2>&1 | grep -v -i warp
export JAX_DEFAULT_MATMUL_PRECISION=highest
python3 train.py --env h1_flat --run-dir $OUT/run run.max_minutes=${TRAIN_MIN:-3} run.checkpoint_every=1000 2>&1 | grep -v -i warp | tr '\r' '\n' | awk 'NR%10==0 || /error|Error|{|}|policy/' | tail -30
rm -rf $OUT/run/checkpoints $OUT/run/tb
timeout 80 python3 eval.py --env h1_flat --policy $OUT/run/policy.npz --episodes 16 --json $OUT/run/eval.json 2>&1 | grep -v -i warp
unset JAX_DEFAULT_MATMUL_PRECISION
timeout 100 python3 bench/throughput.py --env h1_flat --num-envs 4096 8192 --no-train --out $OUT/bench_raw.json 2>&1 | grep -v -i warp
