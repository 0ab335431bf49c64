"""``python -m agents train ...``: the same command line as ``jaxstl``."""

import sys

from agents.cli import main

sys.exit(main())
