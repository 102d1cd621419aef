"""One module per CLI command (see atom_previz.cli)."""
