"""jaxloco: humanoid locomotion training on MuJoCo MJX with PPO, all in JAX."""

__version__ = "0.1.0"
