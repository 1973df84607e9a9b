"""Quaternion helpers in the project convention: unit quaternions, Hamilton product, ``(x, y, z, w)``.

roma does the conversions and the product; this module adds what it lacks: the minimal rotation
between two vectors with its degenerate cases, sign canonicalisation, angles, element-wise slerp,
swing-twist decomposition, and gradient-safe norms. Every function takes any leading batch dims.
"""

from __future__ import annotations

import roma
import torch

# Re-exported roma operations, under the names used across fusepose.
quat_mul = roma.quat_product  #: ``(..., 4) x (..., 4) -> (..., 4)``, Hamilton product ``p q``
quat_to_rotmat = roma.unitquat_to_rotmat  #: ``(..., 4) -> (..., 3, 3)``
rotmat_to_quat = roma.rotmat_to_unitquat  #: ``(..., 3, 3) -> (..., 4)``
rotvec_to_quat = roma.rotvec_to_unitquat  #: ``(..., 3) -> (..., 4)``
quat_to_rotvec = roma.unitquat_to_rotvec  #: ``(..., 4) -> (..., 3)``

_TINY = {torch.float16: 1e-4, torch.bfloat16: 1e-4, torch.float32: 1e-12, torch.float64: 1e-30}


def _tiny(x: torch.Tensor) -> float:
    return _TINY.get(x.dtype, 1e-12)


def safe_norm(v: torch.Tensor, dim: int = -1, keepdim: bool = False) -> torch.Tensor:
    """Euclidean norm whose gradient at the zero vector is 0 instead of NaN."""
    sq = (v * v).sum(dim=dim, keepdim=keepdim)
    small = sq <= _tiny(v)
    return torch.where(small, torch.zeros_like(sq), torch.sqrt(torch.where(small, 1.0, sq)))


def safe_normalize(v: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """``v / |v|``, with the zero vector mapped to zero (finite value and gradient)."""
    sq = (v * v).sum(dim=dim, keepdim=True)
    small = sq <= _tiny(v)
    return torch.where(small, torch.zeros_like(v), v * torch.rsqrt(torch.where(small, 1.0, sq)))


def quat_identity(
    shape: tuple[int, ...] = (), dtype: torch.dtype = torch.float32, device=None
) -> torch.Tensor:
    """Identity quaternions ``shape + (4,)``."""
    q = torch.zeros(*shape, 4, dtype=dtype, device=device)
    q[..., 3] = 1.0
    return q


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    """Conjugate ``(..., 4)``: the inverse of a unit quaternion."""
    return q * q.new_tensor([-1.0, -1.0, -1.0, 1.0])


def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion of the same rotation ``(..., 4)``; a zero quaternion becomes identity."""
    sq = (q * q).sum(-1, keepdim=True)
    small = sq <= _tiny(q)
    ident = torch.zeros_like(q)
    ident[..., 3] = 1.0
    return torch.where(small, ident, q * torch.rsqrt(torch.where(small, 1.0, sq)))


def quat_canonical(q: torch.Tensor) -> torch.Tensor:
    """The representative with ``w >= 0`` of ``q`` / ``-q`` ``(..., 4)``."""
    return torch.where(q[..., 3:4] < 0, -q, q)


def quat_apply(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors ``v`` ``(..., 3)`` by unit quaternions ``q`` ``(..., 4)`` (broadcasting)."""
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * torch.linalg.cross(u.expand_as(v) if u.shape != v.shape else u, v, dim=-1)
    return v + w * t + torch.linalg.cross(u.expand_as(t) if u.shape != t.shape else u, t, dim=-1)


def any_perpendicular(v: torch.Tensor) -> torch.Tensor:
    """A unit vector perpendicular to ``v`` ``(..., 3)``, stable for every direction.

    Crosses ``v`` with the coordinate axis along which ``v`` is smallest; zero ``v`` gives x.
    """
    a = v.abs()
    axis = torch.zeros_like(v)
    smallest = torch.argmin(a, dim=-1, keepdim=True)
    axis.scatter_(-1, smallest, 1.0)
    p = safe_normalize(torch.linalg.cross(v, axis, dim=-1))
    fallback = torch.zeros_like(v)
    fallback[..., 0] = 1.0
    return torch.where((p * p).sum(-1, keepdim=True) > 0.5, p, fallback)


def quat_between(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """The minimal rotation taking the direction of ``u`` onto that of ``v``: ``(..., 3) -> (..., 4)``.

    Its axis is ``u x v`` and its angle the angle between them (no twist about ``u``). Degenerate
    cases give finite values and gradients: a zero-length ``u`` or ``v`` gives the identity;
    antiparallel vectors give a half turn about a perpendicular axis from :func:`any_perpendicular`.
    The result has ``w >= 0``.
    """
    # Unit vectors first (a fixed rest bone ``u`` is normalised before broadcasting, once).
    uh, vh = safe_normalize(u), safe_normalize(v)
    u_zero = (uh * uh).sum(-1, keepdim=True) < 0.5  # False for NaN: NaN stays NaN
    half_turn = torch.cat([any_perpendicular(uh), torch.zeros_like(uh[..., :1])], dim=-1)
    uh, vh = torch.broadcast_tensors(uh, vh)
    w = 1.0 + (uh * vh).sum(-1, keepdim=True)
    q = torch.cat([torch.linalg.cross(uh, vh, dim=-1), w], dim=-1)
    # |q|^2 = 2 w for unit inputs: below ~1e-12 the axis is lost to rounding (antiparallel).
    antiparallel = w < 1e-12 if q.dtype == torch.float64 else w < 1e-6
    degenerate = u_zero | ((vh * vh).sum(-1, keepdim=True) < 0.5)
    q = torch.where(antiparallel, half_turn.expand_as(q), q)
    q = torch.where(degenerate, q.new_tensor([0.0, 0.0, 0.0, 1.0]), q)
    return quat_normalize(q)


def vector_angle(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Angle in radians between vectors ``(..., 3)`` -> ``(...)``, accurate near 0 and pi."""
    u, v = torch.broadcast_tensors(u, v)
    return torch.atan2(safe_norm(torch.linalg.cross(u, v, dim=-1)), (u * v).sum(-1))


def quat_angle(q: torch.Tensor) -> torch.Tensor:
    """Rotation angle in ``[0, pi]`` of unit quaternions ``(..., 4)`` -> ``(...)``."""
    return 2.0 * torch.atan2(safe_norm(q[..., :3]), q[..., 3].abs())


def quat_geodesic(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Geodesic distance (angle of ``p^-1 q``) in ``[0, pi]``, sign-invariant: ``(..., 4) -> (...)``."""
    return quat_angle(quat_mul(quat_conj(p), q))


def quat_slerp(p: torch.Tensor, q: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    """Element-wise spherical interpolation along the shorter arc from ``p`` (t=0) to ``q`` (t=1).

    Args:
        p, q: ``(..., 4)`` unit quaternions.
        t: weights broadcasting to ``(...)``.
    """
    t = torch.as_tensor(t, dtype=p.dtype, device=p.device)
    delta = quat_canonical(quat_mul(quat_conj(p), q))
    return quat_mul(p, rotvec_to_quat(t[..., None] * quat_to_rotvec(delta)))


def swing_twist(q: torch.Tensor, axis: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Split ``q = swing * twist`` with ``twist`` about ``axis`` and ``swing`` perpendicular to it.

    Args:
        q: ``(..., 4)`` unit quaternions.
        axis: ``(..., 3)`` the twist axis (need not be unit), in the frame ``q`` acts on.

    Returns:
        ``(swing, twist)``, both ``(..., 4)``. A half-turn swing (twist undefined) gives the
        identity twist.
    """
    axis = safe_normalize(axis).expand(*q.shape[:-1], 3)
    proj = (q[..., :3] * axis).sum(-1, keepdim=True) * axis
    twist = quat_normalize(torch.cat([proj, q[..., 3:]], dim=-1))
    swing = quat_mul(q, quat_conj(twist))
    return swing, twist
