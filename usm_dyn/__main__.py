"""``python -m usm_dyn``: the ``usm`` command line."""

import sys

from usm_dyn.cli import main

sys.exit(main())
