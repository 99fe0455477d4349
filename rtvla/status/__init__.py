"""HTTP status endpoint: /healthz, /status (JSON), /metrics (Prometheus text)."""
