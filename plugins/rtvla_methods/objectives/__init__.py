"""Training objectives (`rtvla.objectives`)."""
