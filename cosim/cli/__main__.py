"""``python -m cosim.cli``: the ``cosim`` command."""

import sys

from cosim.cli.commands import main

sys.exit(main())
