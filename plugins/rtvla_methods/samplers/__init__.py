"""Flow samplers (`rtvla.samplers`)."""
