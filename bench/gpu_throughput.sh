#!/usr/bin/env bash
# One device call for the throughput figures still unmeasured on a GPU, most wanted first, all
# against one deadline (BUDGET seconds from the start, default 560), JSON under $OUT:
# 1. bench/throughput.py --env h1_flat h1_rough --reset-capacity CAPACITIES (default "1024 128",
#    1024 being the default eighth of 8192 envs): training / raw on each env, rough / flat, and
#    what smaller auto-reset blocks change (throughput.json);
# 2. bench/colliders.py: h1_rough's raw rate with the feet alone against its default knees and
#    upper shins, interleaved rounds (colliders.json);
# 3. bench/gpu_compile.sh on h1_flat: the cold compile of the training step with XLA's defaults
#    and with LLVM's parallel compilation (compile_flags.jsonl), if the time is left.
#   source .whl/install.sh || exit 1; bash bench/gpu_throughput.sh
# NUM_ENVS shrinks every batch (e.g. 16 for a trial run on a CPU, without nvidia-smi).
set -u -o pipefail
start=$(date +%s); budget=${BUDGET:-560}; n=${NUM_ENVS:-8192}
left() { echo $(( start + budget - $(date +%s) )); }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
export JAX_DEFAULT_MATMUL_PRECISION=default PYTHONUNBUFFERED=1
quiet() { grep -v -i warp; }
timeout $(( $(left) * ${THROUGHPUT_SHARE:-60} / 100 )) python3 bench/throughput.py \
  --env h1_flat h1_rough --num-envs $n --train-envs $n --train-calls 2 --precision default \
  --reset-capacity ${CAPACITIES:-1024 128} --out "$OUT"/throughput.json 2>&1 | quiet
echo "throughput done, $(left) s left"
timeout $(( $(left) * 50 / 100 )) python3 bench/colliders.py --env h1_rough \
  --sets none knees,upper_shins --num-envs $n --rounds 3 --out "$OUT"/colliders.json 2>&1 | quiet
echo "colliders done, $(left) s left"
if [ $(left) -gt 60 ]; then
  parallel="--xla_gpu_enable_llvm_module_compilation_parallelism=true"
  parallel+=" --xla_gpu_force_compilation_parallelism=16"
  NUM_ENVS=$n ENVS=h1_flat EACH_S=$(( ($(left) - 10) / 2 )) FLAG_SETS=";$parallel" \
    bash bench/gpu_compile.sh 2>&1 | quiet
fi
echo "end, $(left) s left"
