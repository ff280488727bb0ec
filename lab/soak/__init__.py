"""Soak runs: long runs of the whole chain, their wire checks and their tables."""
