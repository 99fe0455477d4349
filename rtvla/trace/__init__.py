"""Timing provenance: one JSON-lines file per record kind, flushed line by line."""

from rtvla.trace.writer import TRACE_FILES, TraceWriter, read_trace

__all__ = ["TRACE_FILES", "TraceWriter", "read_trace"]
