"""Controller pieces: nominal control, observer, delay line, basis functions, update laws."""

from .basis import Activation as Activation
from .basis import bipolar_sigmoid as bipolar_sigmoid
from .delay_line import DelayLine as DelayLine
from .laws import AdaptiveElement as AdaptiveElement
from .laws import Channel as Channel
from .laws import Regressors as Regressors
from .nominal import NominalController as NominalController
from .nominal import Observer as Observer

__all__ = [
    "Activation",
    "bipolar_sigmoid",
    "DelayLine",
    "AdaptiveElement",
    "Channel",
    "Regressors",
    "NominalController",
    "Observer",
]
