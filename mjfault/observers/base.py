"""What every runtime observer returns, and the interface the runner relies on."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Estimate:
    """One observer's estimates at one control instant.

    Arrays are owned by the observer and overwritten at the next update: the
    runner copies them into its preallocated result arrays.

    xhat : estimate of the plant state, in the plant's ``state_names`` order
    faults : fault name (as named in the scenario, e.g. ``"fa"``) -> estimate
    disturbances : disturbance name (e.g. ``"xi"``) -> estimate
    residuals : residual name -> value (unsigned evaluation signal)
    outputs : plant output name -> estimate, for observers whose design-model
        states are measured quantities of the plant (``output_estimates``)
    """

    xhat: np.ndarray
    faults: dict[str, float] = field(default_factory=dict)
    disturbances: dict[str, float] = field(default_factory=dict)
    residuals: dict[str, float] = field(default_factory=dict)
    outputs: dict[str, float] = field(default_factory=dict)


class Observer:
    """Runtime observer. Built from a synthesis ``Design``; no cvxpy here.

    The runner calls, at the first control instant t_0,
      ``reset(t_0, y_0)``: initialise from the first measurement; return the
      estimate at t_0;
    and at every later instant t_k = k * dt,
      ``update(t_k, u_{k-1}, y_k)``: integrate the observer over
      [t_{k-1}, t_k] with the commanded input held at u_{k-1} (zero-order
      hold, as applied to the plant) and correct with the newest measurement
      y_k; return the estimate at t_k.
    A dropped measurement reaches the observer as the channel's last finite
    value (the runner holds it).
    """

    name: str = "observer"
    fault_names: tuple[str, ...] = ()
    disturbance_names: tuple[str, ...] = ()
    residual_names: tuple[str, ...] = ()
    # plant outputs the observer estimates (Estimate.outputs), scored against the clean outputs
    output_estimates: tuple[str, ...] = ()

    def reset(self, t0: float, y0: np.ndarray) -> Estimate:  # pragma: no cover - interface
        raise NotImplementedError

    def update(self, t: float, u: np.ndarray, y: np.ndarray) -> Estimate:  # pragma: no cover
        raise NotImplementedError
