#!/usr/bin/env bash
# One device call: what the height-field contact (env.physics.hfield_contacts) does to the
# rough envs' speed. Rough / flat raw and training rates at the defaults (closest-point
# contacts), then each rough env's raw rate with MJX's colliders beside jaxloco's, same card.
#   source .whl/install.sh || exit 1; bash bench/gpu_contacts.sh
set -u -o pipefail
n=${NUM_ENVS:-8192}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt"
export JAX_DEFAULT_MATMUL_PRECISION=default
quiet() { grep -v -i warp; }
timeout ${CONTACTS_S:-170} python3 bench/colliders.py --env h1_rough --field hfield_contacts \
  --sets mjx closest --num-envs $n --rounds 3 --out "$OUT"/contacts_h1_rough.json 2>&1 | quiet
timeout ${THROUGHPUT_S:-260} python3 bench/throughput.py --env h1_flat h1_rough --num-envs $n \
  --train-envs $n --train-calls 2 --precision default --out "$OUT"/throughput.json 2>&1 | quiet
timeout ${CONTACTS_S:-170} python3 bench/colliders.py --env g1_rough --field hfield_contacts \
  --sets mjx closest --num-envs $n --rounds 3 --out "$OUT"/contacts_g1_rough.json 2>&1 | quiet
