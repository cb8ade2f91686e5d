"""Plant models: each a Module with a vector field over its full (modeled + unmodeled) state."""

from ._base import AbstractPlant as AbstractPlant
from .flexible_uav import FlexibleUAV as FlexibleUAV
from .spacecraft import Spacecraft as Spacecraft
from .wing_rock import WingRock as WingRock

__all__ = ["AbstractPlant", "FlexibleUAV", "Spacecraft", "WingRock"]
