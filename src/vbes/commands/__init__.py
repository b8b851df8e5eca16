"""The command line, one module per command group; :mod:`vbes.cli` mounts them."""
