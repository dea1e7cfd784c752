#!/usr/bin/env bash
# One device call for the throughput figures still unmeasured on a GPU, most wanted first, all
# against one deadline (BUDGET seconds from the start, default 560), JSON under $OUT:
# 1. bench/throughput.py --env h1_flat h1_rough --reset-capacity CAPACITIES (default "1024 128",
#    1024 being the default eighth of 8192 envs): training / raw on each env, rough / flat, and
#    what smaller auto-reset blocks change (throughput.json; at most THROUGHPUT_S, default 330 s,
#    rows written as they finish);
# 2. bench/colliders.py: h1_rough's raw rate with the feet alone against its default knees and
#    upper shins, interleaved rounds (colliders.json, written at its end; COLLIDERS_S, 100 s);
# 3. if 100 s are left, bench/gpu_compile.sh on h1_flat with LLVM's parallel compilation
#    (--xla_gpu_enable_llvm_module_compilation_parallelism=true
#    --xla_gpu_force_compilation_parallelism=16) in a fresh process (compile_flags.jsonl). Its
#    baseline is step 1's first h1_flat row, whose compile follows the raw program's in the same
#    process and so reuses its autotuning: a cold compile with XLA's defaults is slower still.
#   source .whl/install.sh || exit 1; bash bench/gpu_throughput.sh
# NUM_ENVS shrinks every batch: NUM_ENVS=16 CAPACITIES="4 1" tries it on a CPU (no nvidia-smi).
set -u -o pipefail
start=$(date +%s); budget=${BUDGET:-560}; n=${NUM_ENVS:-8192}
left() { echo $(( start + budget - $(date +%s) )); }
upto() { local t=$(left); [ "$1" -lt "$t" ] && t=$1; [ "$t" -lt 1 ] && t=1; echo $t; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt" 2>&1
export JAX_DEFAULT_MATMUL_PRECISION=default PYTHONUNBUFFERED=1
quiet() { grep --line-buffered -v -i warp; }
timeout $(upto ${THROUGHPUT_S:-330}) python3 bench/throughput.py \
  --env h1_flat h1_rough --num-envs $n --train-envs $n --train-calls 2 --precision default \
  --reset-capacity ${CAPACITIES:-1024 128} --out "$OUT"/throughput.json 2>&1 | quiet
echo "throughput: exit ${PIPESTATUS[0]}, $(left) s left"
timeout $(upto ${COLLIDERS_S:-100}) python3 bench/colliders.py --env h1_rough \
  --sets none knees,upper_shins --num-envs $n --rounds 3 --out "$OUT"/colliders.json 2>&1 | quiet
echo "colliders: exit ${PIPESTATUS[0]}, $(left) s left"
if [ $(left) -gt 100 ]; then
  parallel="--xla_gpu_enable_llvm_module_compilation_parallelism=true"
  parallel+=" --xla_gpu_force_compilation_parallelism=16"
  gpu=$(cat "$OUT/gpu.txt")  # gpu_compile.sh writes it again
  NUM_ENVS=$n ENVS=h1_flat EACH_S=$(( $(left) - 10 )) FLAG_SETS="$parallel" \
    bash bench/gpu_compile.sh 2>&1 | quiet
  echo "$gpu" > "$OUT/gpu.txt"
fi
echo "end, $(left) s left"
