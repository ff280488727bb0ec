"""Subcommands of ``stewart-hil``; see :mod:`hil.cli` for the contract."""
