"""The agent: collector, inference loop, action buffer and publisher on one event loop."""
