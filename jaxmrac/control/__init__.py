"""Controller pieces, each a pure `init`/`step` pair with a NamedTuple state.

Nominal control (2.11) and its integral variant (5.8), the observer (2.12)/(5.15), the
reference model (2.13), the tapped delay line (2.9), basis functions (1.6)–(1.8), (2.72), the
error signals (2.17), (3.2), and the adaptive element with its weight-update laws (2.23),
(3.1), (4.18)–(4.20), (4.59)–(4.62). `docs/architecture.md` shows how the loop steps them.
"""

from .basis import Activation as Activation
from .basis import bipolar_sigmoid as bipolar_sigmoid
from .delay_line import DelayLine as DelayLine
from .delay_line import DelayLineState as DelayLineState
from .error import FilteredError as FilteredError
from .error import FilterState as FilterState
from .error import OutputError as OutputError
from .error import StateError as StateError
from .laws import AdaptiveElement as AdaptiveElement
from .laws import AdaptiveInputs as AdaptiveInputs
from .laws import AdaptiveOutput as AdaptiveOutput
from .laws import AdaptiveState as AdaptiveState
from .laws import Channel as Channel
from .nominal import IntegralController as IntegralController
from .nominal import IntegralState as IntegralState
from .nominal import NominalController as NominalController
from .nominal import NominalState as NominalState
from .nominal import Observer as Observer
from .nominal import ObserverState as ObserverState
from .nominal import ReferenceModel as ReferenceModel

__all__ = [
    "Activation",
    "bipolar_sigmoid",
    "DelayLine",
    "DelayLineState",
    "OutputError",
    "StateError",
    "FilteredError",
    "FilterState",
    "AdaptiveElement",
    "AdaptiveInputs",
    "AdaptiveOutput",
    "AdaptiveState",
    "Channel",
    "NominalController",
    "NominalState",
    "IntegralController",
    "IntegralState",
    "Observer",
    "ObserverState",
    "ReferenceModel",
]
