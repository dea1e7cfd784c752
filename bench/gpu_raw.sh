#!/usr/bin/env bash
# Shortest useful device call: raw h1_flat env steps/s at 4096 and 8192 envs (random actions).
set -u
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > $OUT/gpu.txt
python3 bench/throughput.py --env h1_flat --num-envs 8192 4096 --no-train --repeats 2 --raw-steps 50 --out $OUT/bench_raw.json 2>&1 | grep -v -i warp
