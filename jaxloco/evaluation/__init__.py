"""Evaluation: vmapped MJX evaluation, native MuJoCo sim-to-sim, reports and videos."""
