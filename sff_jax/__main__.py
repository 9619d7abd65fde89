"""`python -m sff_jax`: the same CLI as the `sff-jax` console script."""

import sys

from sff_jax._cli.main import main

sys.exit(main())
