"""Data-parallel training on 4 host CPU devices, in a fresh process (XLA_FLAGS must be set
before JAX starts): a 4-device run, and the same run resumed from its iteration-2 checkpoint
on 1 device, so that iterations 3 and 4 run on 1 and on 4 devices from the same state with the
same global batch (2 minibatches per epoch, episodes that end and reset inside every
rollout)."""

import json
import os
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parent / "scripts" / "parallel_check.py"


def test_four_devices_match_one_and_resume_on_one(tmp_path):
    env = dict(os.environ, XLA_FLAGS=os.environ.get("XLA_FLAGS", "")
               + " --xla_force_host_platform_device_count=4")
    out = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path)], env=env,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    # Episodes end (and envs auto-reset) in every row of every run, so the episode
    # statistics are compared too.
    assert result["fewest_episodes_ended"] > 0, result
    assert result["iterations_resumed"] == [1, 2, 3, 4]
    # Iterations 1-2 are the same 4-device program on the same inputs: equal to the bit.
    assert result["rel_metric_diff_first_two"] == 0.0, result
    # Iterations 3-4 on 1 device against 4, from the same checkpointed state: the same
    # training up to float32 reduction order. Observed on the 2-core CPU: largest relative
    # metric difference 1.1e-5 (episode/reward/track_ang_vel_z_exp), actor weights 7.5e-7
    # apart; the tolerances (kept from the earlier fresh-start comparison, where 1.7e-5 and
    # 6.8e-6 were observed) are 9x and 66x that.
    assert result["rel_metric_diff_1_vs_4"] < 1e-4, result
    assert result["weight_diff_1_vs_4"] < 5e-5, result
