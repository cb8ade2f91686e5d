import os
import sys

import jax

# Design numerics and thesis numbers are checked in float64; float32 is covered explicitly
# by the tests that promise it.
jax.config.update("jax_enable_x64", True)

sys.path.insert(0, os.path.dirname(__file__))  # `import helpers`
