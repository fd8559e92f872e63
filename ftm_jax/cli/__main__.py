"""``python -m ftm_jax.cli ...``: the ``ftm-jax`` command without the installed script."""

import sys

from ftm_jax.cli import main

sys.exit(main())
