"""Benchmarks: the engine against LAMMPS on the same scenes. Scripts that print figures; no tests here."""
