"""Training: the trainer loop, its callbacks (metrics, tests) and ``berth train``."""
