"""The environment: current and wind (the disturbance process) and the environment FMU."""
