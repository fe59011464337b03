r"""Suspension elements: multi-stage (bump-stop) laws, element layout, assembly and forces.

An element is a spring-damper between two bodies at a point along one direction
(:class:`Element`); a vehicle's elements are assembled once into matrices
(:func:`assemble_elements`) so that the forces of a batch of states are a few matrix products
(:func:`suspension_forces`). Which elements a vehicle has, and where, is the vehicle's layout
(:mod:`physics.vehicle.locomotive`).
"""

from __future__ import annotations

import dataclasses
import operator

import numpy as np

from physics.errors import InputError

__all__ = ["multistage_force", "multistage_increments", "friction_force", "Element",
           "ElementSet", "assemble_elements", "suspension_forces", "track_terms"]


def multistage_increments(breakpoints_m, stiffness_n_m):
    r"""Stiffness increments of a multi-stage (bump-stop) element.

    Parameters
    ----------
    breakpoints_m : array_like, shape (..., S)
        Deflections d_j at which the tangent stiffness changes [m], increasing, >= 0.
    stiffness_n_m : array_like, shape (..., S)
        Tangent stiffness k_j from d_j on [N/m], >= 0.

    Returns
    -------
    numpy.ndarray, shape (..., S)
        Increments dk_j = k_j - k_(j-1) (k_0 = 0) [N/m], for :func:`multistage_force`.

    Raises
    ------
    InputError
        Breakpoints not increasing, negative values, or shapes that differ.
    """
    d = np.asarray(breakpoints_m, dtype=float)
    k = np.asarray(stiffness_n_m, dtype=float)
    if d.shape != k.shape or d.ndim == 0:
        raise InputError("breakpoints and stiffness need the same (non-empty) shape",
                         field="breakpoints_m")
    if not (np.isfinite(d).all() and np.isfinite(k).all()) or (d < 0).any() or (k < 0).any():
        raise InputError("breakpoints and stiffness must be finite and >= 0",
                         field="breakpoints_m")
    if (np.diff(d, axis=-1) <= 0).any():
        raise InputError("breakpoints must be strictly increasing", field="breakpoints_m")
    return np.diff(k, axis=-1, prepend=0.0)


def multistage_force(deflection_m, breakpoints_m, increments_n_m):
    r"""Restoring force of a symmetric multi-stage element (bump stop with clearance) [N].

    Parameters
    ----------
    deflection_m : array_like, shape (..., E)
        Element deflection [m], signed.
    breakpoints_m : array_like, shape (E, S)
        Breakpoints d_j [m] of each of the E elements (pad unused stages with a large value).
    increments_n_m : array_like, shape (E, S)
        Stiffness increments dk_j [N/m] (:func:`multistage_increments`; pad with 0).

    Returns
    -------
    numpy.ndarray, shape (..., E)
        Force opposing the deflection [N]: ``-sign(u) sum_j dk_j max(|u| - d_j, 0)``.

    Notes
    -----
    Piecewise-linear and continuous: free below d_1, tangent stiffness k_j between d_j and
    d_(j+1), k_S beyond d_S. This is how we read the "break points / stiffness at the break
    points" of multi-stage elements in Ahmad et al. (2023), Table 2 (the table gives the
    numbers, not the law).

    References
    ----------
    Ahmad, S. et al. (2023), Vehicle System Dynamics, doi:10.1080/00423114.2023.2237620,
    Table 2.
    """
    return _multistage_kernel(np.asarray(deflection_m, dtype=float), breakpoints_m,
                              increments_n_m)


def _multistage_kernel(u, breakpoints_m, increments_n_m):
    """:func:`multistage_force` for a float ndarray ``u`` (same arithmetic, less overhead)."""
    over = np.maximum(np.abs(u)[..., None] - breakpoints_m, 0.0)
    over *= increments_n_m
    return -np.sign(u) * np.add.reduce(over, axis=-1)


# ============================================================================================
# Element layout and assembly
# ============================================================================================

@dataclasses.dataclass(frozen=True)
class Element:
    """One linear spring-damper (with an optional multi-stage stop) between two bodies.

    Parameters
    ----------
    a, b : int
        Body indices; the deflection is the motion of ``a`` minus that of ``b`` at the point.
    point_m : (float, float, float)
        Attachment point (x from the car-body CoG, y left, z above rail) [m].
    direction : int
        0 longitudinal, 1 lateral, 2 vertical.
    stiffness_n_m, damping_n_s_m : float
        Linear stiffness [N/m] and viscous damping [N s/m].
    preload_n : float
        Force at zero deflection [N] (vertical springs: their share of the weight above).
    stop : (breakpoints_m, stiffness_n_m), optional
        Multi-stage element in parallel (:func:`multistage_force`).
    carries : (int, float), optional
        Longitudinal elements: the element carries this share of the longitudinal force that
        the body (index) passes to the body above it (:mod:`physics.vehicle.bodies`).
    slip_force_n : float, optional
        A dry-friction element (:func:`friction_force`): it sticks with the (pre-sliding)
        stiffness ``stiffness_n_m`` up to this force [N] and slides beyond it.
    """

    a: int
    b: int
    point_m: tuple
    direction: int
    stiffness_n_m: float = 0.0
    damping_n_s_m: float = 0.0
    preload_n: float = 0.0
    stop: tuple | None = None
    carries: tuple | None = None
    slip_force_n: float | None = None


def friction_force(deflection_m, slip_m, stiffness_n_m, slip_force_n):
    r"""Force of a dry-friction (elastic-perfectly-plastic) element and its new slip [N], [m].

    Parameters
    ----------
    deflection_m : array_like (..., F)
        Element deflection u [m].
    slip_m : array_like (..., F)
        Accumulated sliding u_s [m] (0: as assembled, square).
    stiffness_n_m : array_like (F,)
        Pre-sliding (stick) stiffness k [N/m].
    slip_force_n : array_like (F,)
        Friction limit F_s [N].

    Returns
    -------
    force : ndarray (..., F)
        Force on the element's first body, opposing the elastic deflection [N].
    slip : ndarray (..., F)
        The sliding after this evaluation [m].

    Notes
    -----
    Return mapping of Coulomb friction with pre-sliding stiffness:
    f = clip(k (u - u_s), -F_s, F_s); sliding updates u_s = u - f / k. Loaded monotonically
    from u_s = 0 the force is the envelope clip(k u, -F_s, F_s), which is what the steady
    state uses (a stop with stiffness k up to F_s / k and 0 beyond); the hysteresis (a warped
    truck stays warped after the curve) lives in the time domain only.

    References
    ----------
    Iwnicki, S., Stichel, S., Orlova, A., Hecht, M. (2015) Dynamics of railway freight
    vehicles, Vehicle System Dynamics 53(7), 995-1033, doi:10.1080/00423114.2015.1037773
    (friction elements of three-piece bogies: 1-D Coulomb laws with stick stiffness).
    """
    u = np.asarray(deflection_m, dtype=float)
    trial = stiffness_n_m * (u - slip_m)
    f = np.minimum(np.maximum(trial, -slip_force_n), slip_force_n)
    return -f, u - f / stiffness_n_m


def _coefficients(x_j, h_j, point, d, apply):
    """Generalised-coordinate coefficients of body j's motion at ``point`` along ``d``."""
    px, py, pz = point[0] - x_j, point[1], point[2] - h_j
    if d == 1:
        return np.array([1.0, 0.0, -pz, 0.0, px])
    if d == 2:
        return np.array([0.0, 1.0, py, -px, 0.0])
    return np.array([0.0, 0.0, 0.0, pz if apply else 0.0, -py])


@dataclasses.dataclass(frozen=True, eq=False)
class ElementSet:
    """The suspension elements of a vehicle as arrays (``E`` elements, ``nq = 5 NB``).

    ``jdef`` (E, nq) maps the body coordinates to the element deflections, ``japp`` (E, nq)
    the element forces to generalised forces, ``jfol`` (E, nq) the follower (lateral)
    components of longitudinal forces; ``t_y``, ``t_p``, ``t_t`` (NB, E) the track offset,
    heading and cant terms of the deflections, ``t_dh`` (NB, E) the heading difference of the
    two bodies; ``kgeo_t`` (nq, nq) the P-delta terms of the preloads; ``mean`` one (n, E)
    matrix per chain level (:class:`~physics.vehicle.bodies.BodySet`) giving each longitudinal
    element's share of the force passed up by each body of that level.
    """

    n: int
    direction: np.ndarray
    k: np.ndarray
    c: np.ndarray
    f0: np.ndarray
    stop_d: np.ndarray
    stop_k: np.ndarray
    has_stop: np.ndarray
    stop_idx: np.ndarray
    stop_d_used: np.ndarray
    stop_k_used: np.ndarray
    jdef: np.ndarray
    jdef_t: np.ndarray
    japp: np.ndarray
    jfol: np.ndarray
    t_y: np.ndarray
    t_p: np.ndarray
    t_t: np.ndarray
    t_dh: np.ndarray
    kgeo_t: np.ndarray
    mean: tuple
    is_x: np.ndarray
    stop_idx_dyn: np.ndarray
    stop_d_dyn: np.ndarray
    stop_k_dyn: np.ndarray
    fric_idx: np.ndarray
    fric_k: np.ndarray
    fric_f: np.ndarray


def assemble_elements(elements, bodies) -> ElementSet:
    """Assemble a list of :class:`Element` on the bodies of a :class:`BodySet`.

    Notes
    -----
    Small-angle kinematics in the moving track frame (see :mod:`physics.vehicle`): lateral
    deflection y + z-lever roll + x-lever yaw, vertical z + y-lever roll - x-lever pitch,
    longitudinal -y-lever yaw (+ z-lever pitch in the applied force only); the track's
    offset, heading and cant difference between the two bodies enter through ``t_*``.
    """
    nb = bodies.n_bodies
    x, h = bodies.x_m, bodies.cog_height_m
    levels = ((tuple(range(bodies.n_frames, nb)),) + tuple(tuple(lv) for lv in bodies.chain))
    n = len(elements)
    nq = nb * 5
    jdef = np.zeros((n, nq))
    japp = np.zeros((n, nq))
    jfol = np.zeros((n, nq))
    ty = np.zeros((nb, n))    # track offset Ytr
    tp = np.zeros((nb, n))    # track heading Psitr
    tt = np.zeros((nb, n))    # cant difference
    dh = np.zeros((nb, n))    # heading difference H_B - H_A
    kgeo = np.zeros((nq, nq))
    mean = [np.zeros((len(lv), n)) for lv in levels]
    stops_d, stops_k = [], []
    for e, el in enumerate(elements):
        a, b, P, d = el.a, el.b, el.point_m, el.direction
        for j, sgn in ((a, 1.0), (b, -1.0)):
            jdef[e, 5 * j:5 * j + 5] += sgn * _coefficients(x[j], h[j], P, d, False)
            japp[e, 5 * j:5 * j + 5] += sgn * _coefficients(x[j], h[j], P, d, True)
            px, py, pz = P[0] - x[j], P[1], P[2] - h[j]
            if d == 1:
                ty[j, e] += sgn
                tp[j, e] += sgn * px
                tt[j, e] += -sgn * P[2]
            elif d == 2:
                tt[j, e] += sgn * P[1]
            else:
                tp[j, e] += -sgn * py
                # follower lateral force on both bodies, in their own frames
                jfol[e, 5 * j:5 * j + 5] += _coefficients(x[j], h[j], P, 1, True)
            if d == 2 and el.preload_n:
                # P-delta terms of the preload: roll -phi pz F, pitch -theta pz F on A
                kgeo[5 * j + 2, 5 * j + 2] += -sgn * pz * el.preload_n
                kgeo[5 * j + 3, 5 * j + 3] += -sgn * pz * el.preload_n
        if d == 0:
            dh[b, e] += 1.0
            dh[a, e] -= 1.0
        if el.carries is not None:
            body, share = el.carries
            for lv, mat in zip(levels, mean, strict=True):
                if body in lv:
                    mat[lv.index(body), e] = share
                    break
            else:
                raise ValueError(f"element {e}: body {body} is not on the longitudinal chain")
        if el.slip_force_n is not None:
            # steady state: the monotonic envelope, a stop of stiffness k up to F_s / k
            if el.stop is not None or not (el.stiffness_n_m > 0 and el.slip_force_n > 0):
                raise ValueError(f"element {e}: a friction element needs k > 0, a slip force "
                                 "> 0 and no stop")
            sd = np.array([0.0, el.slip_force_n / el.stiffness_n_m])
            stops_d.append(sd)
            stops_k.append(multistage_increments(sd, [el.stiffness_n_m, 0.0]))
        elif el.stop is None:
            stops_d.append(np.array([1e3]))
            stops_k.append(np.array([0.0]))
        else:
            sd = np.atleast_1d(np.asarray(el.stop[0], dtype=float))
            sk = np.atleast_1d(np.asarray(el.stop[1], dtype=float))
            stops_d.append(sd)
            stops_k.append(multistage_increments(sd, sk))
    s_max = max(len(v) for v in stops_d)
    sd = np.full((n, s_max), 1e3)
    sk = np.zeros((n, s_max))
    for e in range(n):
        sd[e, :len(stops_d[e])] = stops_d[e]
        sk[e, :len(stops_k[e])] = stops_k[e]
    direction = np.array([el.direction for el in elements])
    has_stop = (sk != 0).any(axis=1)
    stop_idx = np.flatnonzero(has_stop)
    is_fric = np.array([el.slip_force_n is not None for el in elements])
    fric_idx = np.flatnonzero(is_fric)
    if fric_idx.size:
        stop_idx_dyn = np.flatnonzero(has_stop & ~is_fric)
        stop_d_dyn, stop_k_dyn = sd[stop_idx_dyn], sk[stop_idx_dyn]
    else:
        stop_idx_dyn, stop_d_dyn, stop_k_dyn = stop_idx, sd[stop_idx], sk[stop_idx]
    stop_d_used, stop_k_used = sd[stop_idx], sk[stop_idx]
    if not fric_idx.size:
        stop_d_dyn, stop_k_dyn = stop_d_used, stop_k_used     # the same arrays
    return ElementSet(
        n=n, direction=direction,
        k=np.array([0.0 if el.slip_force_n is not None else el.stiffness_n_m
                    for el in elements]),
        c=np.array([el.damping_n_s_m for el in elements]),
        f0=np.array([el.preload_n for el in elements]), stop_d=sd, stop_k=sk,
        has_stop=has_stop, stop_idx=stop_idx, stop_d_used=stop_d_used,
        stop_k_used=stop_k_used, jdef=jdef, jdef_t=np.ascontiguousarray(jdef.T), japp=japp,
        jfol=jfol, t_y=ty, t_p=tp, t_t=tt, t_dh=dh, kgeo_t=np.ascontiguousarray(kgeo.T),
        mean=tuple(mean), is_x=direction == 0, stop_idx_dyn=stop_idx_dyn,
        stop_d_dyn=stop_d_dyn, stop_k_dyn=stop_k_dyn, fric_idx=fric_idx,
        fric_k=np.array([elements[i].stiffness_n_m for i in fric_idx]),
        fric_f=np.array([elements[i].slip_force_n for i in fric_idx]))


# ============================================================================================
# Forces
# ============================================================================================

def track_terms(elements: ElementSet, bodies, inp):
    """Terms of :func:`suspension_forces` that depend on the inputs only.

    Computed once per inputs dict (kept in it under ``"_track"``, checked by the identity of
    its arrays): the track part of the element deflections (M, E), the pseudo-forces
    (centrifugal, gravity in the track plane) and the coupler forces as (M, NB, 5)
    generalised forces.
    """
    src = (inp["ytr"], inp["psitr"], inp["dtheta"], inp["ay"], inp["an"], inp["flat_f"],
           inp["flat_r"], inp["flong"])
    c = inp.get("_track")
    if c is not None and all(map(operator.is_, c["src"], src)):
        return c
    m = inp["ay"].shape[0]
    nb = bodies.n_bodies
    defl = inp["ytr"] @ elements.t_y + inp["psitr"] @ elements.t_p \
        + inp["dtheta"] @ elements.t_t
    mass = bodies.mass
    pseudo = np.zeros((m, nb, 5))
    pseudo[:, :, 0] = mass * inp["ay"]
    pseudo[:, :, 1] = -(mass * inp["an"])
    dz_c = bodies.coupler_height_m - bodies.cog_height_m[0]
    flat = inp["flat_f"] + inp["flat_r"]
    coupler = np.zeros((m, nb, 5))
    coupler[:, 0, 0] = flat
    coupler[:, 0, 2] = -dz_c * flat
    coupler[:, 0, 4] = bodies.coupler_x_m * (inp["flat_f"] - inp["flat_r"])
    coupler[:, 0, 3] = dz_c * (-inp["flong"])
    c = inp["_track"] = dict(src=src, defl=defl, pseudo=pseudo, coupler=coupler)
    return c


def suspension_forces(elements: ElementSet, bodies, q, v, inp, steady, friction_slip=None):
    """Suspension element forces, preload P-delta terms and external forces.

    Parameters
    ----------
    elements : ElementSet
    bodies : physics.vehicle.bodies.BodySet
    q, v : ndarray (M, NB, 5)
        Body positions and velocities (``v`` unused in steady state).
    inp : dict
        Model inputs (:func:`physics.vehicle.inputs.model_inputs`).
    steady : bool
        No damper forces; friction elements on their envelope (:func:`friction_force`).
    friction_slip : ndarray (M, F), optional
        Time domain: the friction elements' accumulated sliding [m] (default 0).

    Returns
    -------
    Q : ndarray (M, NB, 5)
        Generalised forces [N], [N m].
    f : ndarray (M, E)
        Element forces [N].
    slip : ndarray (M, F) or None
        Time domain with friction elements: their sliding after this evaluation.

    Notes
    -----
    f = f0 - k (J_def q + t) - c J_def v + f_stop(J_def q + t) (+ friction); Q = J_app^T f
    + K_geo q + pseudo-forces + coupler forces.
    """
    m = q.shape[0]
    qf = q.reshape(m, -1)
    trk = track_terms(elements, bodies, inp)
    defl = qf @ elements.jdef_t
    defl += trk["defl"]
    f = elements.f0 - elements.k * defl
    if not steady:
        f -= elements.c * (v.reshape(m, -1) @ elements.jdef_t)
    slip = None
    if steady:
        idx = elements.stop_idx
        if idx.size:
            f[:, idx] += _multistage_kernel(defl[:, idx], elements.stop_d_used,
                                            elements.stop_k_used)
    else:
        idx = elements.stop_idx_dyn
        if idx.size:
            f[:, idx] += _multistage_kernel(defl[:, idx], elements.stop_d_dyn,
                                            elements.stop_k_dyn)
        fi = elements.fric_idx
        if fi.size:
            u_s = 0.0 if friction_slip is None else friction_slip
            f_fr, slip = friction_force(defl[:, fi], u_s, elements.fric_k, elements.fric_f)
            f[:, fi] += f_fr
    Q = (f @ elements.japp + qf @ elements.kgeo_t).reshape(m, -1, 5)
    # external forces: pseudo-forces, then couplers (each entry gets at most one term of
    # each, in this order: the same sums as adding them entry by entry)
    Q += trk["pseudo"]
    Q += trk["coupler"]
    return Q, f, slip
