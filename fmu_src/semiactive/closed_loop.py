"""The closed loop road -> plant -> controller in one process, without FMI.

This is the monolithic reference of the co-simulation: the same discrete-time
equations, in the same coupling order as the harness's master (docs/cosimulation.md):
in the macro step from t_k to t_k+1,

1. the road is evaluated at t_k+1, computed as the Road FMU does, t_k + h with
   t_k = k h (not (k + 1) h, which can differ in the last bit);
2. the plant steps with that road height and the command c_cmd(t_k) held;
3. the controller reads the plant's outputs at t_k+1 and returns c_cmd(t_k+1).

So every command uses the measurement of the same instant. With ``scheme="jacobi"`` the
loop is the master's Jacobi scheme instead: in every step the plant gets the road
heights and the command of t_k, the controller the measurement of t_k, and all step.
"""
from __future__ import annotations

import numpy as np

from .plant import PLANT_OUTPUT_INDEX, PLANT_OUTPUT_NAMES, DiscretePlant

A_Z = [PLANT_OUTPUT_INDEX[f"a_z{i}"] for i in (1, 2, 3, 4)]
V_S = [PLANT_OUTPUT_INDEX[f"v_s{i}"] for i in (1, 2, 3, 4)]


def simulate_monolithic(plant: DiscretePlant, road, controller, n_steps: int, scheme: str = "gauss-seidel"):
    """Run the loop for ``n_steps`` steps of ``plant.dt`` from the plant's current state.

    Parameters
    ----------
    plant : DiscretePlant
    road : object with ``heights(t) -> (z_r1, z_r2, z_r3, z_r4)`` [m]
    controller : object with ``output() -> (c_cmd, F_cmd)``, the command for the
        current measurement, and ``step(a_z, v_s) -> (c_cmd, F_cmd)``, which takes the
        measurement of the next instant and returns its command.
    n_steps : int
    scheme : {"gauss-seidel", "jacobi"}
        The master's coupling scheme to reproduce (docs/cosimulation.md).

    Returns
    -------
    dict
        ``time`` (n_steps + 1,) [s], the plant outputs by name, ``c_cmd`` and ``F_cmd``
        (n_steps + 1, 4), all starting at t = 0.
    """
    dt = plant.dt
    Y = np.empty((n_steps + 1, len(PLANT_OUTPUT_NAMES)))
    C = np.empty((n_steps + 1, 4))
    Fc = np.empty((n_steps + 1, 4))
    Y[0] = plant.y
    C[0], Fc[0] = controller.output()
    c_cmd = C[0]
    if scheme == "gauss-seidel":
        for k in range(n_steps):
            plant.step(road.heights(k * dt + dt), c_cmd)
            y = plant.y
            Y[k + 1] = y
            c_cmd, Fc[k + 1] = controller.step(y[A_Z], y[V_S])
            C[k + 1] = c_cmd
    elif scheme == "jacobi":
        z_r = road.heights(0.0)                 # the road's outputs after initialisation
        for k in range(n_steps):
            a_z, v_s = plant.y[A_Z], plant.y[V_S]     # copies: the measurement of t_k
            plant.step(z_r, c_cmd)
            Y[k + 1] = plant.y
            c_cmd, Fc[k + 1] = controller.step(a_z, v_s)
            C[k + 1] = c_cmd
            z_r = road.heights(k * dt + dt)
    else:
        raise ValueError(f"scheme {scheme!r} is not allowed: 'gauss-seidel' or 'jacobi'")
    out = {name: Y[:, i] for i, name in enumerate(PLANT_OUTPUT_NAMES)}
    out.update(time=np.arange(n_steps + 1) * dt, c_cmd=C, F_cmd=Fc)
    return out
