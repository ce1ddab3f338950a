"""Co-simulation: components, the connection plan, the stepper and recorder, the master, SSP read and write, and ``berth simulate``."""
