"""Soak runs, fault injection and the checks behind them (issue 9)."""
