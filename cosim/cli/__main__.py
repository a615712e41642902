"""``python -m cosim.cli``: the ``cosim`` command."""

import sys

from cosim.cli.sweep_commands import main

sys.exit(main())
