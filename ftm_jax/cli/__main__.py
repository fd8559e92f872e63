"""``python -m ftm_jax.cli``: the ``ftm-jax`` command (:func:`ftm_jax.cli.main`)."""

import sys

from ftm_jax.cli import main

sys.exit(main())
