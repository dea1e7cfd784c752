"""Tasks: the registry, task envs (commands, observations, reward tables, terminations), reward terms, curricula."""
