"""Data-parallel training on 4 host CPU devices, in a fresh process (XLA_FLAGS must be set
before JAX starts): same global batch on 1 and 4 devices, with 2 minibatches per epoch and
episodes that end and reset inside every rollout, and a 4-device checkpoint resumed on 1
device."""

import json
import os
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parent / "scripts" / "parallel_check.py"


def test_four_devices_match_one_and_resume_on_one(tmp_path):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    out = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path)], env=env,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    # Episodes end (and envs auto-reset) in every row of every run, so the episode
    # statistics are compared too.
    assert result["fewest_episodes_ended"] > 0, result
    # Same training up to float32 reduction order over 4 iterations. Observed on the 2-core
    # CPU: largest relative metric difference 1.7e-5 (train/policy_loss), actor weights
    # 6.8e-6 apart; the tolerances are 6-7x that. (With each device permuting only its
    # own rows, as before the minibatches were global: 15.6 and 0.08.)
    assert result["rel_metric_diff_1_vs_4"] < 1e-4, result
    assert result["weight_diff_1_vs_4"] < 5e-5, result
    # An N-device checkpoint resumes on M devices and continues the same run. Observed:
    # 1.4e-5 relative (train/policy_loss), weights 5.2e-7 apart; tolerances 7-10x that.
    assert result["iterations_resumed"] == [1, 2, 3, 4]
    assert result["rel_metric_diff_4_vs_4to1"] < 1e-4, result
    assert result["weight_diff_4_vs_4to1"] < 5e-6, result
