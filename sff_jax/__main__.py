"""`python -m sff_jax`: the same CLI as the `sff-jax` console script."""

import sys

from ._cli import main

sys.exit(main())
