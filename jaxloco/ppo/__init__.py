"""PPO for jaxloco: pure-JAX, one jitted graph per training iteration."""

from jaxloco.ppo.train import PPOConfig, TrainState, make_train, policy_apply  # noqa: F401
