"""Subcommands of the `ugp` CLI, one module each (see `ugp_core.cli`)."""
