"""``python -m master``: see :mod:`master.cli`."""
import sys

from .cli import main

sys.exit(main())
