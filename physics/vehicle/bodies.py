r"""The rigid bodies of a vehicle model and the path of the longitudinal forces between them.

A vehicle is a set of bodies in index order: first the *frame bodies* (car body first, then
bogie frames, bolsters, ...), each with five degrees of freedom relative to the track at its
own position (lateral ``y``, vertical ``z``, roll ``phi``, pitch ``theta``, yaw ``psi``), then
the wheelsets, with lateral ``y`` and yaw ``psi`` as degrees of freedom (vertical position and
roll follow from the wheel-rail contact, :mod:`physics.vehicle.contact`) and spin ``omega``.

Longitudinal motions of the bodies relative to each other are not degrees of freedom: the
longitudinal forces follow statically from the creep forces, the coupler force and
d'Alembert's inertia, passed from the wheelsets up a tree to the car body (``chain``): level 0
is the wheelsets; each further level is a tuple of bodies, each of which collects a
contiguous, equal-sized group of the level below (a locomotive: wheelsets -> bogie frames ->
car body; a three-piece-bogie wagon: wheelsets -> side frames -> bolsters -> car body).
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["BodySet", "body_inertia"]


@dataclasses.dataclass(frozen=True, eq=False)
class BodySet:
    """Bodies of one vehicle model (arrays in body index order).

    Parameters
    ----------
    names : tuple of str
        Body names, frame bodies first (car body at 0), then the wheelsets.
    x_m : ndarray (NB,)
        Longitudinal position of each body's centre from the car-body CoG [m], + forward.
    cog_height_m : ndarray (NB,)
        Centre-of-gravity height above the rail top [m].
    inertia : ndarray (NB, 5)
        Generalised masses for (y, z, roll, pitch, yaw): mass, mass [kg], roll, pitch, yaw
        inertias [kg m^2].
    n_wheelsets : int
        Number of wheelsets (the last ``n_wheelsets`` bodies).
    wheelset_names : tuple of str
        ``{bogie}{axle}`` of each wheelset (DESIGN.md, "Wheels").
    chain : tuple of tuple of int
        Levels of the longitudinal force path above the wheelsets (see the module
        docstring); the last level's bodies pass their force to the car body.
    coupler_height_m, coupler_x_m : float
        Coupler height above rail and distance of each coupler from the car-body CoG [m].
    spin_inertia_kg_m2 : float
        Equivalent rotating inertia of one wheelset (and what turns with it) [kg m^2].
    motor_reaction : bool
        Frame-mounted traction motors: the axle torques react on the pitch of the first
        chain level's bodies (the bogie frames).
    chain_masses : tuple of tuple of float, optional
        Masses whose d'Alembert force each chain body passes up [kg], per level (default the
        bodies' own: give more where a body off the chain accelerates with it).
    """

    names: tuple
    x_m: np.ndarray
    cog_height_m: np.ndarray
    inertia: np.ndarray
    n_wheelsets: int
    wheelset_names: tuple
    chain: tuple
    coupler_height_m: float
    coupler_x_m: float
    spin_inertia_kg_m2: float
    motor_reaction: bool = False
    chain_masses: tuple | None = None

    @property
    def n_bodies(self) -> int:
        return len(self.names)

    @property
    def n_frames(self) -> int:
        """Number of five-degree-of-freedom bodies (all but the wheelsets)."""
        return len(self.names) - self.n_wheelsets

    @property
    def mass(self) -> np.ndarray:
        return self.inertia[:, 0]

    @property
    def wheel_names(self) -> tuple:
        """``{bogie}{axle}{side}`` of each wheel, wheelset-major, left before right."""
        return tuple(f"{ws}{s}" for ws in self.wheelset_names for s in ("l", "r"))

    @property
    def dof_mask(self) -> np.ndarray:
        """(NB, 5) bool: which generalised coordinates are degrees of freedom."""
        mask = np.zeros((self.n_bodies, 5), dtype=bool)
        nf = self.n_frames
        mask[:nf] = True
        mask[nf:, 0] = True
        mask[nf:, 4] = True
        return mask


def body_inertia(bodies) -> np.ndarray:
    """(NB, 5) generalised masses of a sequence of
    :class:`~physics.vehicle.params.RigidBodyParams` (mass, mass, roll, pitch, yaw)."""
    return np.array([[b.mass_kg, b.mass_kg, b.roll_inertia_kg_m2, b.pitch_inertia_kg_m2,
                      b.yaw_inertia_kg_m2] for b in bodies])
