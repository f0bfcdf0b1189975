"""``python -m hapticnav.cli``: the ``hapticnav`` command."""

import sys

from hapticnav.cli import main

sys.exit(main())
