"""``python -m granmech.cli``: the ``granmech`` command."""

import sys

from . import main

sys.exit(main())
