"""``python -m nishita_jax.bench``."""

import sys

from . import main

sys.exit(main())
