"""Fault injection: each fault of docs/reliability.md injected into a running chain."""
