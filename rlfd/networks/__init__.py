"""The networks and their training primitives: the MLPs and critics, the fused Adam, the replay buffers."""
