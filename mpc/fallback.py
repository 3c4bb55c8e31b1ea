"""The fallback that never fails: a PD law on the wall-frame state, allocated and saturated.

Used for a tick when the QP solver fails or misses its deadline. The allocation keeps the
yaw moment at zero; saturation scales the whole force vector (and then the change from the
previous command) rather than clipping thrusters one by one, so the direction and the zero
moment survive it.
"""

from __future__ import annotations

import numpy as np

from mpc.model import ThrusterModel, rotation


def allocation_inverse(model: ThrusterModel, failed: np.ndarray) -> np.ndarray:
    """(m, 2) matrix from a body force (N, x and y) to thruster forces with zero yaw moment
    whose net force is the closest to it: least squares in the null space of the moment row,
    failed thrusters at zero."""
    working = ~failed
    arm = model.moment_arm[working]
    null = np.linalg.svd(arm[None, :])[2][1:].T if np.any(arm) else np.eye(len(arm))
    inverse = np.zeros((model.n_thrusters, 2))
    inverse[working] = null @ np.linalg.pinv(model.allocation[:, working] @ null)
    return inverse


def allocate(inverse: np.ndarray, force_w: np.ndarray, psi: float) -> np.ndarray:
    """Thruster forces (N, unbounded) for force_w (N, wall frame); inverse from above."""
    return inverse @ (rotation(psi).T @ force_w)


def saturate(
    model: ThrusterModel, forces: np.ndarray, previous: np.ndarray, max_step_n: np.ndarray
) -> np.ndarray:
    """Scale forces into the thrust bounds, then the change from previous into max_step_n."""
    bound = np.where(forces >= 0, model.max_forward_n, model.max_reverse_n)
    scale = min(1.0, float(np.min(bound / np.maximum(np.abs(forces), 1e-12))))
    change = forces * scale - previous
    step = min(1.0, float(np.min(max_step_n / np.maximum(np.abs(change), 1e-12))))
    return previous + step * change


def pd_forces(
    model: ThrusterModel,
    *,
    distance_error: float | None,
    velocity: np.ndarray,
    velocity_ref: np.ndarray,
    psi: float,
    disturbance_w: np.ndarray,
    kp: float,
    kd: float,
    previous: np.ndarray,
    max_step_n: np.ndarray,
    inverse: np.ndarray,
) -> np.ndarray:
    """Saturated PD forces. Velocities (v_x, v_y) in m/s, wall frame (mpc.model);
    distance_error = d_ref - d (m), None in velocity mode; disturbance_w (N, wall frame) is
    cancelled, drag compensated; inverse from allocation_inverse; previous: the last command,
    failed thrusters at zero."""
    acceleration = kd * (velocity_ref - velocity)
    if distance_error is not None:
        acceleration[0] -= kp * distance_error  # d grows away from the wall: along -x
    r = rotation(psi)
    drag_w = r @ model.drag_body(r.T @ velocity)
    force_w = model.mass_kg * acceleration - drag_w - disturbance_w
    return saturate(model, allocate(inverse, force_w, psi), previous, max_step_n)
