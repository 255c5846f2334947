"""Planar serial arms with brakes: forward kinematics and Jacobians.

A mechanism is given by its link lengths ``links`` (n,) in m and, optionally, a
linear transmission ``T`` (n, n) from brake coordinates β to joint angles,
θ = T β. Without a transmission the brakes sit on the joints (T = I).
The paper's tendon-coupled arm (Eq. 10) is ``cvt_transmission(k)``.

All functions take joint angles ``theta`` of shape (..., n) in rad and are
vectorised over the leading axes.

Which functions check their input. The general entry points
``forward_kinematics``, ``joint_positions``, ``jacobian`` and
``brake_coordinates`` validate it (``validate_links``, ``validate_angles``,
``validate_transmission``) and raise ``MechanismError`` naming the argument
(``links``, ``theta``, ``transmission``): a link ≤ 0, NaN or inf, the wrong
number of angles, a transmission of the wrong shape or a singular one. The
validation costs a few µs per call and nothing that matters per
configuration of a vectorised call. The per-tick functions of the 1 kHz
loops assume valid input and check nothing: ``endpoint_and_jacobian`` (the
planner, the wall and the device nodes), ``joint_jacobian`` (the device
dynamics, every physics step), ``joint_angles`` and ``sdof_acceleration``
(the planner's locking guard). Their callers validate once, at start-up
(the nodes check their parameters with the ``validate_*`` helpers).

One configuration in plain floats: ``endpoint_and_jacobian``, ``joint_points`` and
``theta_of`` are the kernels of ``kernels.serial`` (``kernels.two_link`` for two links),
which agree with the numpy functions here within ``kernels.BOUND``.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import MechanismError, SingularConfigurationError

# Relative tolerance below which a determinant or a norm counts as zero.
SINGULAR_TOL = 1e-9


def _as_floats(value, argument: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):  # ragged lists, strings: numpy's own message names nothing
        raise MechanismError(argument, f"expected numbers, got {value!r}") from None


# Beyond this, products of lengths (l², J^T J) lose the precision the maths needs, and 1e308 overflows
# to inf; the analysis command line takes lengths up to it too.
MAX_LINK_LENGTH_M = 1e6

# Up to this many values a Python loop checks faster than numpy's ufuncs (one scalar call).
_SMALL = 64


def _all_finite(arr: np.ndarray) -> bool:
    if arr.size <= _SMALL:
        return all(map(math.isfinite, arr.ravel().tolist()))
    return bool(np.isfinite(arr).all())


def validate_links(links) -> np.ndarray:
    """Link lengths as a float array (n,), n ≥ 1, every length finite, > 0 and ≤ MAX_LINK_LENGTH_M (m)."""
    arr = _as_floats(links, "links")
    if arr.ndim != 1 or arr.size == 0:
        raise MechanismError("links", "expected a non-empty list of link lengths")
    # One pass for the common case: NaN, inf, ≤ 0 and too long all fail 0 < l ≤ MAX_LINK_LENGTH_M.
    if not (all(0 < x <= MAX_LINK_LENGTH_M for x in arr.tolist()) if arr.size <= _SMALL
            else ((arr > 0) & (arr <= MAX_LINK_LENGTH_M)).all()):
        if not _all_finite(arr):
            raise MechanismError("links", "link lengths must be finite numbers")
        if (arr > 0).all():
            raise MechanismError("links", f"link lengths must be ≤ {MAX_LINK_LENGTH_M:g} m, got {arr.tolist()}")
        raise MechanismError("links", f"link lengths must be > 0 m, got {arr.tolist()}")
    return arr


def validate_angles(theta, n: int, argument: str = "theta") -> np.ndarray:
    """Angles as a float array (..., n), all finite."""
    arr = _as_floats(theta, argument)
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise MechanismError(argument, f"expected {n} values (one per joint), got shape {arr.shape}")
    if not _all_finite(arr):
        raise MechanismError(argument, "values must be finite numbers")
    return arr


def validate_transmission(transmission, n: int) -> np.ndarray:
    """A square, finite, non-singular transmission matrix T (n, n) with θ = T β."""
    T = _as_floats(transmission, "transmission")
    if T.shape != (n, n):
        raise MechanismError("transmission", f"expected a {n}x{n} matrix for {n} joints, got shape {T.shape}")
    if not _all_finite(T):
        raise MechanismError("transmission", "entries must be finite numbers")
    # det of T scaled to max |T_ij| = 1: scale-free, and no overflow for large entries.
    top = float(np.abs(T).max())
    if top > 0 and n == 2:  # closed form: np.linalg.det costs more than the rest of a 2-link jacobian()
        (a, b), (c, d) = (T / top).tolist()
        det = a * d - b * c
    else:
        det = float(np.linalg.det(T / top)) if top > 0 else 0.0
    if abs(det) <= SINGULAR_TOL:
        raise MechanismError("transmission", "matrix is singular: brake coordinates would not determine the joint angles")
    return T


def _validated(links, theta, transmission=None):
    links = validate_links(links)
    theta = validate_angles(theta, links.size, "theta")
    T = None if transmission is None else validate_transmission(transmission, links.size)
    return links, theta, T


def cvt_transmission(k: float) -> np.ndarray:
    """Transmission of the tendon-coupled arm, Eq. 10: θ2 = k θ3 − k θ1.

    Brakes act on θ1 and θ3, so β = (θ1, θ3) and θ = T β with
    T = [[1, 0], [−k, k]]. ``k`` (dimensionless) is the pulley ratio P1:P2,
    varied by a CVT; k = 0 decouples θ2 from the brakes and is rejected.

    Example: k = 2, brakes at β = (θ1, θ3) = (45°, 90°) give θ2 = 2·90° − 2·45° = 90°,
    the paper's posture, and the Jacobian w.r.t. the brakes is J_θ T:

    >>> import numpy as np
    >>> from passive_haptics.mechanism import cvt_transmission, jacobian, joint_angles
    >>> T = cvt_transmission(2.0)
    >>> T.tolist()
    [[1.0, 0.0], [-2.0, 2.0]]
    >>> np.degrees(joint_angles(np.radians([45, 90]), T)).round(3).tolist()
    [45.0, 90.0]
    >>> (jacobian([1.0, 1.0], np.radians([45, 90]), T).round(3) + 0.0).tolist()
    [[0.0, -1.414], [1.414, -1.414]]
    """
    k = float(k)
    if not np.isfinite(k) or k == 0.0:
        raise MechanismError("cvt", f"ratio k must be finite and non-zero, got {k}")
    return np.array([[1.0, 0.0], [-k, k]])


def brake_coordinates(theta, transmission=None) -> np.ndarray:
    """Brake coordinates β = T⁻¹ θ (rad) for joint angles θ (..., n). Validates its input."""
    theta = _as_floats(theta, "theta")
    theta = validate_angles(theta, theta.shape[-1] if theta.ndim else 1, "theta")
    if transmission is None:
        return theta.copy()
    T = validate_transmission(transmission, theta.shape[-1])
    return np.linalg.solve(T, theta[..., None])[..., 0]


def joint_angles(beta, transmission=None) -> np.ndarray:
    """Joint angles θ = T β (rad) for brake coordinates β (..., n). Assumes valid input (per tick)."""
    beta = np.asarray(beta, dtype=float)
    if transmission is None:
        return beta.copy()
    return beta @ np.asarray(transmission, dtype=float).T


def _absolute_angles(theta):
    # Link m points along φ_m = θ_1 + ... + θ_m (Denavit-Hartenberg, planar).
    return np.cumsum(theta, axis=-1)


def forward_kinematics(links, theta) -> np.ndarray:
    """Endpoint position (..., 2) in m (Section 3: x = l1 c1 + l2 c12, y = l1 s1 + l2 s12).

    Validates ``links`` and ``theta`` (``MechanismError``).

    Example: the paper's configuration θ = (45°, 90°), l1 = l2 = 1 m puts the
    endpoint P straight above the base (``+ 0.0`` turns a rounded −0.0 into 0.0):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import forward_kinematics
    >>> (forward_kinematics([1.0, 1.0], np.radians([45, 90])).round(3) + 0.0).tolist()
    [0.0, 1.414]
    """
    return _forward_kinematics(*_validated(links, theta)[:2])


def _forward_kinematics(links, theta) -> np.ndarray:
    # Unchecked: for loops that validated once (simulate_guidance).
    phi = _absolute_angles(np.asarray(theta, dtype=float))
    return np.stack([(links * np.cos(phi)).sum(-1), (links * np.sin(phi)).sum(-1)], axis=-1)


def joint_positions(links, theta) -> np.ndarray:
    """Positions of the base, every joint and the endpoint, (..., n + 1, 2) in m. Validates its input."""
    links, theta, _ = _validated(links, theta)
    phi = _absolute_angles(theta)
    seg = np.stack([links * np.cos(phi), links * np.sin(phi)], axis=-1)
    base = np.zeros(seg.shape[:-2] + (1, 2))
    return np.concatenate([base, np.cumsum(seg, axis=-2)], axis=-2)


def joint_jacobian(links, theta) -> np.ndarray:
    """Endpoint Jacobian w.r.t. the joint angles, (..., 2, n) in m/rad.

    For two links this is the paper's
    J = [[−l1 s1 − l2 s12, −l2 s12], [l1 c1 + l2 c12, l2 c12]] (Section 3).
    Assumes valid input: the device dynamics call it every physics step.
    """
    links = np.asarray(links, dtype=float)
    phi = _absolute_angles(np.asarray(theta, dtype=float))
    # Column j sums the links from j outwards: total − (cumulative sum before j).
    lx = links * np.cos(phi)
    ly = links * np.sin(phi)
    cx, cy = np.cumsum(lx, -1), np.cumsum(ly, -1)
    jx = -(cy[..., -1:] - cy + ly)
    jy = cx[..., -1:] - cx + lx
    return np.stack([jx, jy], axis=-2)


def jacobian(links, theta, transmission=None) -> np.ndarray:
    """Endpoint Jacobian w.r.t. the brake coordinates, J_β = J_θ T, (..., 2, n).

    Endpoint velocity v = J_β β̇ (m/s) and brake torques τ = J_βᵀ F (Eq. 5) for
    an endpoint force F (N). Validates ``links``, ``theta`` and ``transmission``
    (``MechanismError`` naming the argument).

    Example: at the paper's θ = (45°, 90°), l1 = l2 = 1 m (Section 3's
    J = [[−l1 s1 − l2 s12, −l2 s12], [l1 c1 + l2 c12, l2 c12]]), θ̇ = (−1, 2) rad/s
    moves P in −y (region 2 of Section 4: θ̇1 < 0, θ̇2 > 0), and a force of 1 N in
    −x needs the brake torques Jᵀ F (Eq. 5):

    >>> import numpy as np
    >>> from passive_haptics.mechanism import jacobian
    >>> J = jacobian([1.0, 1.0], np.radians([45, 90]))
    >>> (J.round(3) + 0.0).tolist()
    [[-1.414, -0.707], [0.0, -0.707]]
    >>> ((J @ [-1.0, 2.0]).round(3) + 0.0).tolist()
    [0.0, -1.414]
    >>> (J.T @ [-1.0, 0.0]).round(3).tolist()
    [1.414, 0.707]
    """
    return _jacobian(*_validated(links, theta, transmission))


def _jacobian(links, theta, transmission=None) -> np.ndarray:
    # Unchecked: for loops that validated once (simulate_guidance).
    J = joint_jacobian(links, theta)
    if transmission is None:
        return J
    return J @ np.asarray(transmission, dtype=float)


def sdof_acceleration(links, theta, transmission=None) -> np.ndarray:
    """Second derivative of the endpoint along each SDOF line, (..., n, 2) in m/rad².

    Row i is d²x/dβ_i² with every other brake coordinate fixed: the curvature
    of the path traced when only brake i is free (Fig. 8). Used to decide on
    which side of a wall an SDOF line bends when it is tangent to it.
    Assumes valid input: the planner's locking guard calls it per tick.

    Example: at θ = (45°, 90°), l1 = l2 = 1 m, SDOF1 (the circle of radius √2
    about joint 1, tangent to −x at P) bends towards −y, towards the base:

    >>> import numpy as np
    >>> from passive_haptics.mechanism import sdof_acceleration
    >>> (sdof_acceleration([1.0, 1.0], np.radians([45, 90])).round(3) + 0.0).tolist()
    [[0.0, -1.414], [0.707, -0.707]]
    """
    links = np.asarray(links, dtype=float)
    theta = np.asarray(theta, dtype=float)
    n = links.shape[-1]
    T = np.eye(n) if transmission is None else np.asarray(transmission, dtype=float)
    phi = _absolute_angles(theta)
    # Moving β_i turns link m by w_m = Σ_{j≤m} T_ji; x'' = −Σ_m l_m w_m² (cos φ_m, sin φ_m).
    w = np.cumsum(T, axis=0).T  # (n_brake, n_link)
    lc = links * np.cos(phi)
    ls = links * np.sin(phi)
    ax = -(lc[..., None, :] * w**2).sum(-1)
    ay = -(ls[..., None, :] * w**2).sum(-1)
    return np.stack([ax, ay], axis=-1)


def require_regular(jacobian_matrix, argument: str = "theta") -> None:
    """Raise ``SingularConfigurationError`` if J_β Jᵀ_β is singular anywhere.

    The FME (Eq. 6) and the reference forces need the rank-2 Jacobian; this is
    the check a front end makes before reporting them.
    """
    J = np.asarray(jacobian_matrix, dtype=float)
    M = J @ np.swapaxes(J, -1, -2)
    det = M[..., 0, 0] * M[..., 1, 1] - M[..., 0, 1] * M[..., 1, 0]
    scale = (M[..., 0, 0] + M[..., 1, 1]) ** 2
    bad = ~(det > SINGULAR_TOL * scale)
    if np.any(bad):
        raise SingularConfigurationError(
            argument, "singular configuration: the endpoint cannot move in some direction, "
            "so the FME and the reference forces are undefined there"
        )
