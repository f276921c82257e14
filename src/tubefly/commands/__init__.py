"""Subcommands of the ``tubefly`` command that belong to no one experiment (the top layer)."""
