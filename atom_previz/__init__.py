"""atom_previz: previsualization in robotics with atoms (Ronkko's atomic approach)."""
__version__ = "0.1.0"
