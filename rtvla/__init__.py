"""rtvla: a real-time runtime for flow-matching vision-language-action policies."""

__version__ = "0.1.0"
