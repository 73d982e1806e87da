"""pdejepa: goal-agnostic control of PDEs with a joint-embedding world model."""

__version__ = "0.1.0"
