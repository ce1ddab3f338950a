"""Berthing environments: the gymnasium env over the co-simulation master and its batched numpy twin."""
