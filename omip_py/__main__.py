"""``python -m omip_py`` runs the omip-py command."""

import sys

from omip_py.cli import main

sys.exit(main())
