"""Example third-party rtvla plugins."""
