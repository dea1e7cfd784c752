#!/usr/bin/env bash
# One device call: the cold compile of the training step under sets of XLA GPU flags, each in
# a fresh process (XLA keeps what it autotuned within one), h1_flat then h1_rough at 8192 envs.
#   source .whl/install.sh || exit 1; bash bench/gpu_compile.sh
# FLAG_SETS: ';'-separated XLA_FLAGS values ("" is XLA's defaults); ENVS; NUM_ENVS; EACH_S
# (time limit per process; the defaults, 3 sets x 2 envs x 90 s, fit one 600 s call). JSON
# lines to $OUT/compile_flags.jsonl as they finish; each process's whole log to $OUT/logs/
# (a run cut off or failed has no JSON line, and its log says why).
set -u -o pipefail
n=${NUM_ENVS:-8192}
sets=${FLAG_SETS:-";--xla_gpu_enable_llvm_module_compilation_parallelism=true;--xla_gpu_enable_llvm_module_compilation_parallelism=true --xla_gpu_autotune_level=0"}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt"
export JAX_DEFAULT_MATMUL_PRECISION=default
IFS=';' read -r -a flag_sets <<< "$sets"
mkdir -p "$OUT/logs"
i=0
for env in ${ENVS:-h1_flat h1_rough}; do
  for flags in "${flag_sets[@]}"; do
    i=$((i + 1)); log="$OUT/logs/$i-$env.log"; echo "XLA_FLAGS=$flags" > "$log"
    XLA_FLAGS="$flags" timeout ${EACH_S:-90} python3 bench/throughput.py --env $env \
      --num-envs $n --no-raw --train-calls 1 2>&1 | tee -a "$log" | grep '^{' \
      | python3 -c "import json, sys; [print(json.dumps({**json.loads(l), 'xla_flags': sys.argv[1]}))
                    for l in sys.stdin]" "$flags" | tee -a "$OUT/compile_flags.jsonl"
  done
done
