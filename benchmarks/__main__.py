"""`python -m benchmarks [--quick] [--json PATH]`, `python -m benchmarks --readme [--from PATH]`
(see `benchmarks/suite.py`)."""

import sys

from benchmarks.suite import main

sys.exit(main())
