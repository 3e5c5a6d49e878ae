"""The one interface every torque controller implements (cf. ros2_control's controller).

The loop owns the arrays; a controller writes its torque into `tau` and its internals into
`internals`, both preallocated, and allocates nothing per step. Given the same sequence of
inputs it returns bit-identical torques (replay and lockstep reruns rely on it).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from configs.schema import Config, ModelConfig, RobotConfig, TrajectoryConfig
from controller.kinematics import inverse
from numeric.samples import FRESH

N_INTERNALS = 8



class Samples:
    """Per joint, what the loop knows of this cycle's encoder sample; filled in place.

    `kind[j]` is FRESH, MISSING (no frame in the cycle's window), LATE (no frame in the
    window, but the last one came after its own window) or REJECTED (a frame came but was
    garbage or physically impossible). `age[j]` is the number of cycles since q[j] was
    measured: 0 when fresh. A controller must not difference a stale q: it coasts on its
    own prediction for that joint until a fresh sample comes back.
    """

    def __init__(self) -> None:
        self.kind = np.zeros(2, dtype=np.int64)
        self.age = np.zeros(2, dtype=np.int64)

    def set_fresh(self) -> None:
        self.kind[:] = FRESH
        self.age[:] = 0


@dataclass(frozen=True)
class ControlTask:
    """What every controller is told of its job besides its own parameters: the cycle, the
    arm's geometry, the path (its tuning and its neurons' placement follow it), the torque
    it may ask for (anti-windup) and the model of the arm (controller/nominal.py)."""

    period_s: float
    robot: RobotConfig
    trajectory: TrajectoryConfig
    torque_limit_nm: tuple[float, float]
    model: ModelConfig

    @classmethod
    def of(cls, config: Config) -> ControlTask:
        return cls(config.loop.period_s, config.robot, config.trajectory, config.safety.torque_limit_nm,
                   config.model)

    def mid_pose(self) -> tuple[float, float]:
        """The joint pose the controllers linearise at and centre on: the inverse kinematics
        of the path's middle, or the excitation's own joint centre."""
        tr, rb = self.trajectory, self.robot
        if tr.kind == "excitation":
            return tr.excitation.centre_rad
        return inverse(*tr.mid_point(), rb.l1_m, rb.l2_m, rb.elbow)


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
        samples: Samples,
    ) -> np.ndarray:
        """One period: q(k) (the last accepted sample of each joint: stale where
        samples.age > 0), q_ref(k), q_ref(k+1), the torque actually sent at k-1 (after the
        safety clamp), and what became of this cycle's samples. Returns self.tau."""

    def weights(self) -> np.ndarray | None:
        """Flat view of the adaptive weights for the decimated log channel; None if none."""
        return None
