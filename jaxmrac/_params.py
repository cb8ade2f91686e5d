"""Named parameters: the names a study samples and a tuner tunes, mapped to array leaves.

Each component that has such numbers lists them with `parameters() -> {name: Parameter}`, its
getter relative to the component; `jaxmrac.sim.ClosedLoop.parameters()` and `.replace()` put
the components' lists together. `Parameter` is public as `jaxmrac.Parameter`, for the
components users write (a plant's `parameters()`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple


class Parameter(NamedTuple):
    """One named number of a component.

    Attributes:
        get: the array leaf, from the component (``lambda plant: plant.Lambda``).
        range: what values make sense: ``"positive"``, ``"nonnegative"`` or ``"real"``
            (checked by `replace` where the value is concrete).
        doc: what it is, with the thesis' equation.
        finite: whether it must be finite (``mu = inf`` switches the μ-term off).
        unit: its unit, for axis labels and tables (``"kg m²"``, ``"rad/s"``, ``"–"`` for a
            pure number); ``""`` where none is given (entries of mixed units, or a gain whose
            unit depends on the basis), and the label is then the name alone.
    """

    get: Callable[[Any], Any]
    range: str
    doc: str
    finite: bool = True
    unit: str = ""


def label(name: str, unit: str) -> str:
    """An axis label: ``"J (kg m²)"``, or the name alone where the unit is not given."""
    return f"{name} ({unit})" if unit else name


def within(params: dict[str, Parameter], get: Callable[[Any], Any]) -> dict[str, Parameter]:
    """`params` of a sub-component reached by `get` from its owner."""
    return {
        name: p._replace(get=lambda owner, g=p.get: g(get(owner))) for name, p in params.items()
    }
