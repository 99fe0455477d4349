"""Robot drivers shipped with rtvla (registered as `rtvla.robots` entry points)."""
