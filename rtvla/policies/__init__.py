"""Policy backends shipped with rtvla (registered as `rtvla.policies` entry points)."""
