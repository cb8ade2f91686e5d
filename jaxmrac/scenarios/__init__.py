"""The thesis' examples with the thesis' numbers as defaults.

Every number a study varies is reachable by name on the system they return
(`ClosedLoop.parameters()`, `ClosedLoop.replace(...)`), with the same names as the keyword
arguments here where there is one (``gamma``, ``mu``, ``Lambda``, ``tau``, ...).
"""

from ._flexible_uav import LAMBDA_FIG32 as LAMBDA_FIG32
from ._flexible_uav import flexible_uav as flexible_uav
from ._flexible_uav import flexible_uav_design as flexible_uav_design
from ._spacecraft import COMMAND as COMMAND
from ._spacecraft import LAMBDA_FIG22 as LAMBDA_FIG22
from ._spacecraft import NOISE_PSD as NOISE_PSD
from ._spacecraft import spacecraft as spacecraft
from ._spacecraft import spacecraft_design as spacecraft_design
from ._wing_rock import wing_rock as wing_rock
from ._wing_rock import wing_rock_design as wing_rock_design
from ._wing_rock import wing_rock_observer_speed as wing_rock_observer_speed

__all__ = [
    "flexible_uav",
    "flexible_uav_design",
    "LAMBDA_FIG32",
    "spacecraft",
    "spacecraft_design",
    "wing_rock",
    "wing_rock_design",
    "wing_rock_observer_speed",
    "COMMAND",
    "LAMBDA_FIG22",
    "NOISE_PSD",
]
