"""An open-loop run of the simulated plant: a voltage sequence in, the angles out.

Units: V in, rad out, one row per plant step (``plant.dt`` s). Re-exported by
:mod:`pantograph_sim.plant`; report sections 4.2-4.5 identify and validate the model on such runs.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .plant import PantographPlant


def simulate_open_loop(plant: PantographPlant, voltages: Any) -> tuple[np.ndarray, np.ndarray]:
    """Apply ``voltages`` (N, 2) [V], one row per step, from the plant's current state.

    Returns ``(positions, measurements)``, each (N + 1, 2): row k is the true angle [rad] and the
    encoder measurement [rad] after k steps (row 0 = before the first command), i.e. row k is what
    a controller would read when it sends row k of ``voltages``. Raises ValueError before stepping
    if ``voltages`` is not a finite (N, 2) array.
    """
    from .plant import PantographPlant  # the plant module re-exports this function

    if not isinstance(plant, PantographPlant):
        raise ValueError(f"plant must be a PantographPlant, got {plant!r}")
    try:
        u = np.asarray(voltages, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("voltages must be a real (N, 2) array") from None
    if u.ndim != 2 or u.shape[1] != 2:
        raise ValueError(f"voltages must have shape (N, 2), got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("voltages must be finite (NaN/inf found)")
    n = u.shape[0]
    pos = np.empty((n + 1, 2))
    meas = np.empty((n + 1, 2))
    pos[0] = plant.position
    meas[0] = plant.measure()
    rows = u.tolist()
    for k in range(n):
        plant.step(rows[k])
        if plant._core is not None:
            pos[k + 1] = plant.position
        else:
            pos[k + 1] = (plant._tha, plant._thb)
        meas[k + 1] = plant.measure()
    return pos, meas

