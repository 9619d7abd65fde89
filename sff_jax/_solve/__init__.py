"""Solvers as objects, the one `solve` entry point and the CasADi peers (the `Solution` they
return lives in `sff_jax._scoring`)."""
