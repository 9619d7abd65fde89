"""Many scenarios at once: sweeps, their directories, plots, and the benchmark."""
