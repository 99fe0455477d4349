"""Flow-matching integration shared by every sampler."""
