"""``python -m jaxmrac``: the command line (`jaxmrac.cli`), as the ``jaxmrac`` script."""

import sys

from .cli import main

sys.exit(main())
