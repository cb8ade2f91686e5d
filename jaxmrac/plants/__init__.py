"""Plant models: each a Module with a vector field over its full (modeled + unmodeled) state."""

from ._base import AbstractPlant as AbstractPlant
from .spacecraft import Spacecraft as Spacecraft
from .wing_rock import WingRock as WingRock

__all__ = ["AbstractPlant", "Spacecraft", "WingRock"]
