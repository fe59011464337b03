r"""The statically determined longitudinal force chain and the last step of the evaluation.

Longitudinal motions of the bodies relative to each other are not degrees of freedom
(:mod:`physics.vehicle.bodies`): the mean longitudinal force of every element follows from the
contact forces, the coupler force and d'Alembert's inertia, passed up the chain from the
wheelsets to the car body (:func:`longitudinal_chain`); :func:`finish` adds it, its lateral
(follower) components and the traction motors' reaction to the generalised forces.
"""

from __future__ import annotations

import numpy as np

__all__ = ["longitudinal_chain", "finish"]

#: generalised-force entries (y, yaw, z, roll) of a wheelset that take contact sums 0..3
_SUM_TO_Q = np.array([0, 4, 1, 2])
#: ndarray.sum without its Python wrapper (the same reduction)
_sum = np.add.reduce


def longitudinal_chain(model, fx_axle, ax):
    """Mean longitudinal force of every element [N] (M, E), statically from the chain.

    Parameters
    ----------
    model : physics.vehicle.model.VehicleModel
    fx_axle : ndarray (M, NW)
        Longitudinal contact force on each wheelset [N].
    ax : ndarray (M,)
        Longitudinal acceleration [m/s^2].

    Notes
    -----
    Level 0: F_w = Fx_w - m_w a; level k: F_j = sum of the F of its group - m_j a; each
    longitudinal element carries its share of the force its body passes up.
    """
    m = fx_axle.shape[0]
    levels = model._chain
    mass, mean, _ = levels[0]
    f = fx_axle - mass * ax[:, None]
    f_mean = f @ mean
    for mass, mean, n in levels[1:]:
        f = _sum(f.reshape(m, n, -1), axis=2) - mass * ax[:, None]
        f_mean += f @ mean
    return f_mean


def finish(model, Q, f, q, sums, inp, motor_torque):
    """Add the contact sums, the longitudinal chain and the motor reaction to Q (in place).

    Parameters
    ----------
    model : physics.vehicle.model.VehicleModel
    Q : ndarray (M, NB, 5)
        Generalised forces of :func:`~physics.vehicle.suspension.suspension_forces`.
    f : ndarray (M, E)
        Element forces [N].
    q : ndarray (M, NB, 5)
        Constrained coordinates.
    sums : ndarray (M, NW, 6)
        Contact sums of :func:`~physics.vehicle.contact.wheel_rail_forces`.
    inp : dict
        Model inputs.
    motor_torque : ndarray (M, NW)
        Axle torques reacting on the bogie frames [N m].

    Returns
    -------
    ndarray (M,)
        The longitudinal acceleration [m/s^2]: (sum Fx - FLong) / m_total unless imposed.
    """
    m = Q.shape[0]
    nf = model.n_frames
    el = model.elements
    # wheelsets' lateral, yaw, vertical, roll entries (one fancy add, same sums)
    Q[:, nf:, _SUM_TO_Q] += sums[..., :4]
    fx_axle = sums[..., 5]
    # longitudinal chain (statically determined mean forces)
    if inp["ax"] is None:
        ax = (_sum(fx_axle, axis=1) - inp["flong"]) / model.total_mass
    else:
        ax = inp["ax"]
    f_mean = longitudinal_chain(model, fx_axle, ax)
    Qm = f_mean @ el.japp
    # follower (lateral) components of all longitudinal element forces
    heading = q[:, :, 4] + inp["psitr"]
    fx_el = np.where(el.is_x, f + f_mean, 0.0)
    Qm += (fx_el * (heading @ el.t_dh) * 0.5) @ el.jfol
    Q += Qm.reshape(m, model.n_bodies, 5)
    # motor torque reaction on the bogie frames (frame-mounted drive)
    mb = model._motor_bodies
    if mb is not None:
        Q[:, mb, 3] -= _sum(motor_torque.reshape(m, mb.stop - mb.start, -1), axis=2)
    return ax
