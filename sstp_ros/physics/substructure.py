"""The numerical substructure as a step function: 'given measured force, give the next command'.

The NS integrator node and the offline simulator both drive this class, so HS over DDS and
HS offline are the same computation.
"""

from __future__ import annotations

import numpy as np

from sstp_ros.physics.integrators import make_integrator
from sstp_ros.physics.structure import Structure


class NumericalSubstructure:
    """n independent tests of one structure under ground accelerations ag (n, n_steps + 1)."""

    def __init__(self, structure: Structure, integrator: str, dt: float, ag: np.ndarray):
        self.structure = structure
        self.dt = dt
        self.integrator = make_integrator(integrator, structure, dt)
        # external force -M iota a_g for every step, (n, n_steps + 1, ndof)
        self._force = -np.asarray(ag)[:, :, None] * (structure.M @ structure.iota)[None, None, :]
        self.n_steps = self._force.shape[1] - 1
        self.reset()

    def reset(self) -> None:
        self.k = 0
        self.state = self.integrator.start(self._force.shape[0], self._force[:, 0])
        self._u_next: np.ndarray | None = None

    @property
    def done(self) -> bool:
        return self.k >= self.n_steps

    @property
    def time(self) -> float:
        return self.k * self.dt

    def next_command(self) -> np.ndarray:
        """PS elongations (n, m) targeted at step k + 1."""
        if self.done:
            raise RuntimeError("test finished: no further command")
        self._u_next = self.integrator.predict(self.state)
        return self._u_next @ self.structure.B.T

    def close_step(self, force: np.ndarray) -> None:
        """Close step k + 1 with the measured PS force (n, m) answering next_command()."""
        if self._u_next is None:
            raise RuntimeError("close_step() without a pending command")
        self.k += 1
        self.state = self.integrator.correct(
            self.state, self._u_next, np.asarray(force, float), self._force[:, self.k]
        )
        self._u_next = None
