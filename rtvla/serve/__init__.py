"""`rtvla serve`: a local policy backend behind an openpi-compatible websocket (and a same-host
shared-memory socket), shared by many robots with windowed batching in fair order."""
