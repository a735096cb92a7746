"""``python -m drake_formation.cli``: the drake-formation command."""

import sys

from drake_formation.cli import main

sys.exit(main())
