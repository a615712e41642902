"""``python -m cosim.cli``: the ``cosim`` command."""

import sys

from cosim.cli.entry import main

sys.exit(main())
