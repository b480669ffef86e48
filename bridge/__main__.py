"""``python -m bridge`` is ``mua-nbv``."""

import sys

from bridge.cli import main

sys.exit(main())
