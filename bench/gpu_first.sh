#!/usr/bin/env bash
# One device call, most valuable first (the lease may cut it short; $OUT comes back anyway):
# h1_flat raw at 4096 and 8192 envs with training at 8192 (fp32 matmuls), h1_rough at 8192,
# then an h1_flat training run and an evaluation of its policy.
set -u
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > $OUT/gpu.txt
python3 bench/throughput.py --env h1_flat --num-envs 4096 8192 --train-envs 8192 --precision highest --train-calls 2 --out $OUT/bench_flat.json 2>&1 | grep -v -i warp
timeout 150 python3 bench/throughput.py --env h1_rough --num-envs 8192 --precision highest --train-calls 2 --out $OUT/bench_rough.json 2>&1 | grep -v -i warp
export JAX_DEFAULT_MATMUL_PRECISION=highest
python3 train.py --env h1_flat --run-dir $OUT/run run.max_minutes=${TRAIN_MIN:-3} run.checkpoint_every=1000 2>&1 | grep -v -i warp | tr '\r' '\n' | awk 'NR%10==0 || /error|Error|{|}|policy/' | tail -30
rm -rf $OUT/run/checkpoints $OUT/run/tb
timeout 80 python3 eval.py --env h1_flat --policy $OUT/run/policy.npz --episodes 16 --json $OUT/run/eval.json 2>&1 | grep -v -i warp
