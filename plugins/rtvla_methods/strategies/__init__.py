"""Execution strategies (`rtvla.strategies`)."""
