"""The `sff-jax` command line."""
