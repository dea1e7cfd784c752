"""Learning: PPO in one jitted graph, networks, normaliser, auto-reset, data parallelism, the env
contract."""
