"""Solvers as objects, the one `solve` entry point, `Solution`, and the CasADi peers."""
