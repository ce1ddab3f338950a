"""Model-predictive behaviour expansion: MPBE, its C rollout kernel, the dynamics models, the NMPC expert and the plan governor."""
