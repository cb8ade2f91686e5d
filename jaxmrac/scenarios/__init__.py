"""The thesis' examples with the thesis' numbers as defaults."""

from .wing_rock import wing_rock as wing_rock
from .wing_rock import wing_rock_design as wing_rock_design

__all__ = ["wing_rock", "wing_rock_design"]
