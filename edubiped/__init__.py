"""edubiped: physics-based character animation with deep reinforcement learning, for teaching."""

__version__ = "0.1.0"
