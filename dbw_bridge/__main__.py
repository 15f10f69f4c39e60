"""``python -m dbw_bridge`` is the ``dbw-bridge`` command."""

import sys

from dbw_bridge.cli import main

sys.exit(main())
