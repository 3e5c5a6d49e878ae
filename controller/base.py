"""The one interface every torque controller implements (cf. ros2_control's controller).

The loop owns the arrays; a controller writes its torque into `tau` and its internals into
`internals`, both preallocated, and allocates nothing per step. Given the same sequence of
inputs it returns bit-identical torques (replay and lockstep reruns rely on it).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

N_INTERNALS = 8


class Controller(ABC):
    """A discrete-time joint-torque controller for the two horizontal joints."""

    name: str = "controller"

    def __init__(self) -> None:
        self.tau = np.zeros(2)              # output of the last step, N·m
        self.s = np.zeros(2)                # sliding surface (or equivalent) of the last step
        self.internals = np.zeros(N_INTERNALS)

    @abstractmethod
    def reset(self, q0: np.ndarray) -> None:
        """Start from rest at the measured pose q0: clear integrators, histories, weights."""

    @abstractmethod
    def step(
        self,
        q: np.ndarray,
        q_ref: np.ndarray,
        q_ref_next: np.ndarray,
        tau_last: np.ndarray,
    ) -> np.ndarray:
        """One period: measured q(k), q_ref(k), q_ref(k+1), and the torque actually sent at
        k-1 (after the safety clamp). Returns self.tau."""

    def weights(self) -> np.ndarray | None:
        """Flat view of the adaptive weights for the decimated log channel; None if none."""
        return None
