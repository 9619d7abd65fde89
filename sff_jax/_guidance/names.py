"""The guided methods' names and defaults, importable without JAX (the CLI's `--help`)."""

GUIDED = ("mpsp", "gmpsp")
"""The methods that re-plan (MPSP, G-MPSP)."""
FEEDBACK = ("lqr", "sdre", "fsdre", "lqr-nn")
"""The feedback controllers, flown on the estimate at every step."""
GUIDE_METHODS = (*GUIDED, *(f"{m}-open" for m in GUIDED), *FEEDBACK)
"""What `sff-jax guide --method` flies: MPSP and G-MPSP re-planning (`mpsp`, `gmpsp`) or
open loop (`mpsp-open`, `gmpsp-open`: the first plan flown out), and the feedback
controllers."""
DEFAULT_REPLAN_ITERATIONS = 3
"""Updates a re-plan may take (it stops earlier once the solver's stopping rules hold)."""
