"""Running: a training run (config, run directory, loop, checkpoints, logging, plots)."""
