"""Data-parallel training on 4 host CPU devices, in a fresh process (XLA_FLAGS must be set
before JAX starts): same global batch on 1 and 4 devices, and a 4-device checkpoint resumed
on 2 devices."""

import json
import os
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parent / "scripts" / "parallel_check.py"


def test_four_devices_match_one_and_resume_on_two(tmp_path):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    out = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path)], env=env,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    # Stated tolerance: same training up to float32 reduction order over 4 iterations.
    assert result["rel_metric_diff_1_vs_4"] < 1e-3, result
    assert result["weight_diff_1_vs_4"] < 1e-3, result
    # An N-device checkpoint resumes on M devices and continues the same run.
    assert result["iterations_resumed"] == [1, 2, 3, 4]
    assert result["rel_metric_diff_4_vs_4to2"] < 1e-3, result
    assert result["weight_diff_4_vs_4to2"] < 1e-4, result
