"""ras_torchrl: robust Reach-Avoid-Stay control with two-step max-min deep RL."""

__version__ = "0.1.0"
