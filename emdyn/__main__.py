"""``python -m emdyn ...``: the ``emdyn`` command."""

import sys

from emdyn.cli.main import main

sys.exit(main())
