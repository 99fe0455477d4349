"""Offline evaluation: sampled chunks against recorded demonstrations (`rtvla offline`)."""
