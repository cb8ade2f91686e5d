"""`jaxmrac mubar SCENARIO [--set KEY=VALUE ...]`: the design's μ̄ (Lemma 2.2.1)."""

from __future__ import annotations

import sys


def add_parser(sub):
    from .cli import add_scenario

    m = sub.add_parser(
        "mubar",
        help="the limit mu_bar of Lemma 2.2.1 for a scenario's design",
        description="Print mu_bar of (2.24) for a scenario's design: A_e = A - LC of its "
        "observer, B, C_e = M C with its output map, Q0 (default the identity; another with "
        "--set Q0='[[...], ...]'), and the mu the scenario uses. Example: jaxmrac mubar "
        "wing_rock --set kappa=10",
    )
    add_scenario(m, "--set kappa=10")
    return m


def run(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from . import tuning
    from .cli import pairs, scenario

    try:
        kwargs = pairs(args.set)
        kwargs.setdefault("allow_mu_above_mu_bar", True)  # report, do not refuse
        system = scenario(args.scenario, kwargs)
        if system.adaptive is None:
            raise ValueError(
                "the scenario has no adaptive element (--set adaptive=False), so no mu to "
                "bound: leave adaptive on"
            )
        err = getattr(system.adaptive, "error", None)
        if getattr(getattr(err, "error", err), "M", None) is None:
            raise ValueError(
                "this configuration's law has no output-error map M (e.g. basis=state-mrac "
                "adapts on the state error), so Lemma 2.2.1 gives it no mu_bar"
            )
        Q0 = kwargs.get("Q0")
        mb = tuning.mu_bar_of(system, None if Q0 is None else np.asarray(Q0, dtype=float))
    except (ValueError, TypeError) as err:
        print(f"jaxmrac mubar: {err}", file=sys.stderr)
        return 2
    mu = float(np.asarray(system.parameters()["mu"]))
    where = "below" if mu < mb else "NOT below"
    print(f"{args.scenario}: mu_bar = {mb:.6g} (Lemma 2.2.1); the scenario's mu = {mu:g} is "
          f"{where} it")  # fmt: skip
    return 0
