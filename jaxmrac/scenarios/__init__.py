"""The thesis' examples with the thesis' numbers as defaults."""

from .spacecraft import spacecraft as spacecraft
from .spacecraft import spacecraft_design as spacecraft_design
from .wing_rock import wing_rock as wing_rock
from .wing_rock import wing_rock_design as wing_rock_design

__all__ = ["spacecraft", "spacecraft_design", "wing_rock", "wing_rock_design"]
