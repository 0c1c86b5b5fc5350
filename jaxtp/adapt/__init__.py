"""Online adaptation to a remapped control (issue 13): action-map estimation from the transition
model's prediction errors, a residual model adapter with planning, baselines and the protocol."""
