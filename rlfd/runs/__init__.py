"""A run folder's records: checkpoints, provenance, and the fault points that test their crash safety."""
