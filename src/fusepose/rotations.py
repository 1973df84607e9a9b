"""Quaternion helpers in the project convention: unit quaternions, Hamilton product, xyzw.

roma does the conversions and the product; this module adds what it lacks: the minimal rotation
between two vectors with its degenerate cases, sign canonicalisation, angles, element-wise slerp,
swing-twist decomposition, and gradient-safe norms. Every function takes any leading batch dims.
"""

from __future__ import annotations

import roma
import torch

import fusepose._tuning as tuning

# Re-exported roma operations, under the names used across fusepose.
quat_to_rotmat = roma.unitquat_to_rotmat  #: ``(..., 4) -> (..., 3, 3)``
rotmat_to_quat = roma.rotmat_to_unitquat  #: ``(..., 3, 3) -> (..., 4)``
rotvec_to_quat = roma.rotvec_to_unitquat  #: ``(..., 3) -> (..., 4)``
quat_to_rotvec = roma.unitquat_to_rotvec  #: ``(..., 4) -> (..., 3)``

_TINY = {torch.float16: 1e-4, torch.bfloat16: 1e-4, torch.float32: 1e-12, torch.float64: 1e-30}

Components = tuple[torch.Tensor, ...]


def zero_tolerance(x: torch.Tensor) -> float:
    """Squared norm at or below which a vector of ``x``'s dtype counts as zero."""
    return _TINY.get(x.dtype, 1e-12)


def antiparallel_tolerance(x: torch.Tensor) -> float:
    """``1 + cos`` below which two unit vectors of ``x``'s dtype count as antiparallel and the
    rotation axis is chosen (:func:`quat_between`). At ``1 + cos = w`` the vectors are
    ``sqrt(2 w)`` from antiparallel, the error of the chosen half turn; ``w`` itself carries the
    rounding of ``1 + u.v`` (~1e-16 in float64), which the axis from ``u x v`` turns into an error
    of about ``1e-16 / sqrt(2 w)``. Float64's 1e-15 keeps both under 5e-8 rad (1e-12 let the half
    turn be 1.4e-6 rad off); float32 keeps 1e-6."""
    return 1e-15 if x.dtype == torch.float64 else 1e-6


def safe_norm(v: torch.Tensor, dim: int = -1, keepdim: bool = False) -> torch.Tensor:
    """Euclidean norm whose gradient at the zero vector is 0 instead of NaN."""
    sq = (v * v).sum(dim=dim, keepdim=keepdim)
    small = sq <= zero_tolerance(v)
    return torch.where(small, torch.zeros_like(sq), torch.sqrt(torch.where(small, 1.0, sq)))


def safe_normalize(v: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """``v / |v|``, with the zero vector mapped to zero (finite value and gradient)."""
    sq = (v * v).sum(dim=dim, keepdim=True)
    small = sq <= zero_tolerance(v)
    return torch.where(small, torch.zeros_like(v), v * torch.rsqrt(torch.where(small, 1.0, sq)))


# The Hamilton product as a bilinear form: (p q)_k = sum_ij p_i q_j M[4 i + j, k], xyzw.
_PRODUCT_TERMS = (  # (i, j, k, sign)
    (3, 0, 0, 1), (0, 3, 0, 1), (1, 2, 0, 1), (2, 1, 0, -1),
    (3, 1, 1, 1), (0, 2, 1, -1), (1, 3, 1, 1), (2, 0, 1, 1),
    (3, 2, 2, 1), (0, 1, 2, 1), (1, 0, 2, -1), (2, 3, 2, 1),
    (3, 3, 3, 1), (0, 0, 3, -1), (1, 1, 3, -1), (2, 2, 3, -1),
)  # fmt: skip
_PRODUCT_MATRIX: dict[tuple[torch.dtype, torch.device, bool], torch.Tensor] = {}


def _product_matrix(dtype: torch.dtype, device: torch.device, conj: bool) -> torch.Tensor:
    """``M`` ``(16, 4)`` with ``p q = outer(p, q).flatten() @ M`` (``conj``: ``p^-1 q``, unit p)."""
    key = (dtype, device, conj)
    if key not in _PRODUCT_MATRIX:
        m = torch.zeros(16, 4, dtype=dtype, device=device)
        for i, j, k, sign in _PRODUCT_TERMS:
            m[4 * i + j, k] = -sign if conj and i < 3 else sign
        _PRODUCT_MATRIX[key] = m
    return _PRODUCT_MATRIX[key]


def _stack(c: Components, dim: int) -> torch.Tensor:
    shapes = {x.shape for x in c}
    return torch.stack(c if len(shapes) == 1 else torch.broadcast_tensors(*c), dim=dim)


def _mul_components(a: Components, b: Components, conj: bool) -> Components:
    """Hamilton product ``a b`` (``conj``: ``a^-1 b`` for unit ``a``) of xyzw components, as
    fused multiply-adds; any broadcastable component shapes."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    s = -1 if conj else 1  # the conjugate folded into the signs of a's vector part
    x = torch.addcmul(
        torch.addcmul(torch.addcmul(aw * bx, ax, bw, value=s), ay, bz, value=s), az, by, value=-s
    )
    y = torch.addcmul(
        torch.addcmul(torch.addcmul(aw * by, ax, bz, value=-s), ay, bw, value=s), az, bx, value=s
    )
    z = torch.addcmul(
        torch.addcmul(torch.addcmul(aw * bz, ax, by, value=s), ay, bx, value=-s), az, bw, value=s
    )
    w = torch.addcmul(
        torch.addcmul(torch.addcmul(aw * bw, ax, bx, value=-s), ay, by, value=-s), az, bz, value=-s
    )
    return x, y, z, w


def _product(p: torch.Tensor, q: torch.Tensor, dim: int, conj: bool) -> torch.Tensor:
    if (
        dim in (-1, p.ndim - 1)
        and not torch.compiler.is_compiling()
        and max(p.numel(), q.numel()) <= tuning.BILINEAR_MAX
    ):  # few elements: two kernels, the fewest dispatches
        dtype = torch.promote_types(p.dtype, q.dtype)
        outer = (p[..., :, None] * q[..., None, :]).flatten(-2)
        return outer @ _product_matrix(dtype, outer.device, conj)
    return _stack(_mul_components(p.unbind(dim), q.unbind(dim), conj), dim)


def quat_mul(p: torch.Tensor, q: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Hamilton product ``p q``: ``(..., 4) x (..., 4) -> (..., 4)`` (leading dims broadcast).

    ``dim`` is the component dim (``1`` for the batch-last ``(J, 4, c)`` blocks of the FK
    kernels). Small inputs take one outer product and one matrix product, large ones and
    compiled graphs fused multiply-adds on the components (crossover in :mod:`fusepose._tuning`).
    """
    return _product(p, q, dim, conj=False)


def quat_conj_mul(p: torch.Tensor, q: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """``p^-1 q`` for unit ``p`` (the rotation of ``q`` relative to ``p``), as :func:`quat_mul`
    with the conjugate folded into the signs: ``(..., 4) x (..., 4) -> (..., 4)``."""
    return _product(p, q, dim, conj=True)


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
    small = sq <= zero_tolerance(q)
    ident = torch.zeros_like(q)
    ident[..., 3] = 1.0
    return torch.where(small, ident, q * torch.rsqrt(torch.where(small, 1.0, sq)))


def quat_canonical(q: torch.Tensor) -> torch.Tensor:
    """The representative with ``w >= 0`` of ``q`` / ``-q`` ``(..., 4)``."""
    return torch.where(q[..., 3:4] < 0, -q, q)


def _cross_components(u: Components, v: Components) -> Components:
    ux, uy, uz = u
    vx, vy, vz = v
    return (
        torch.addcmul(uy * vz, uz, vy, value=-1),
        torch.addcmul(uz * vx, ux, vz, value=-1),
        torch.addcmul(ux * vy, uy, vx, value=-1),
    )


def _components_form(dim: int, *xs: torch.Tensor) -> bool:
    return (
        dim not in (-1, xs[0].ndim - 1)
        or torch.compiler.is_compiling()
        or max(x.numel() for x in xs) >= tuning.CROSS_COMPONENTS_MIN
    )


def cross(u: torch.Tensor, v: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """``u x v`` over the component dim ``dim`` (size 3; leading dims broadcast):
    ``torch.linalg.cross`` for small inputs, a component form (3 fused products, one stack) for
    large ones (crossover in :mod:`fusepose._tuning`)."""
    if not _components_form(dim, u, v):
        if u.shape != v.shape:
            u, v = torch.broadcast_tensors(u, v)
        return torch.linalg.cross(u, v, dim=-1)
    return _stack(_cross_components(u.unbind(dim), v.unbind(dim)), dim)


def quat_apply(q: torch.Tensor, v: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Rotate vectors ``v`` ``(..., 3)`` by unit quaternions ``q`` ``(..., 4)`` (broadcasting;
    ``dim`` the component dim): ``t = 2 u x v``, ``v + w t + u x t`` with ``u`` the vector part."""
    if not _components_form(dim, q, v):
        u, w = q[..., :3], q[..., 3:]
        t = 2.0 * cross(u, v)
        return v + w * t + cross(u, t)
    gx, gy, gz, gw = q.unbind(dim)
    vx, vy, vz = v.unbind(dim)
    tx, ty, tz = (2 * c for c in _cross_components((gx, gy, gz), (vx, vy, vz)))
    return _stack((
        torch.addcmul(torch.addcmul(torch.addcmul(vx, gw, tx), gy, tz), gz, ty, value=-1),
        torch.addcmul(torch.addcmul(torch.addcmul(vy, gw, ty), gz, tx), gx, tz, value=-1),
        torch.addcmul(torch.addcmul(torch.addcmul(vz, gw, tz), gx, ty), gy, tx, value=-1),
    ), dim)  # fmt: skip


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
    """The minimal rotation taking the direction of ``u`` onto that of ``v``:
    ``(..., 3) -> (..., 4)``.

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
    antiparallel = w < antiparallel_tolerance(q)
    degenerate = u_zero | ((vh * vh).sum(-1, keepdim=True) < 0.5)
    q = torch.where(antiparallel, half_turn.expand_as(q), q)
    q = torch.where(degenerate, q.new_tensor([0.0, 0.0, 0.0, 1.0]), q)
    return quat_normalize(q)


def vector_angle(u: torch.Tensor, v: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """Angle in radians between vectors ``(..., 3)`` -> ``(...)`` (``dim`` the component dim),
    ``atan2(|u x v|, u.v)``: accurate near 0 and pi, zero gradient where the cross product is
    zero, NaN where either vector is NaN. Large inputs take the component form (as :func:`cross`:
    fused multiply-adds, no stacked intermediate)."""
    if not _components_form(dim, u, v):
        return torch.atan2(safe_norm(cross(u, v), -1), (u * v).sum(-1))
    (ux, uy, uz), (vx, vy, vz) = u.unbind(dim), v.unbind(dim)
    cx, cy, cz = _cross_components((ux, uy, uz), (vx, vy, vz))
    sq = torch.addcmul(torch.addcmul(cx * cx, cy, cy), cz, cz)
    small = sq <= zero_tolerance(sq)
    norm = torch.where(small, 0.0, torch.sqrt(torch.where(small, 1.0, sq)))
    return torch.atan2(norm, torch.addcmul(torch.addcmul(ux * vx, uy, vy), uz, vz))


def quat_angle(q: torch.Tensor) -> torch.Tensor:
    """Rotation angle in ``[0, pi]`` of unit quaternions ``(..., 4)`` -> ``(...)``."""
    return 2.0 * torch.atan2(safe_norm(q[..., :3]), q[..., 3].abs())


def quat_geodesic(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Geodesic distance (angle of ``p^-1 q``) in ``[0, pi]``, sign-invariant:
    ``(..., 4) -> (...)``."""
    return quat_angle(quat_conj_mul(p, q))


def quat_slerp(p: torch.Tensor, q: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    """Element-wise spherical interpolation along the shorter arc from ``p`` (t=0) to ``q`` (t=1).

    Args:
        p, q: ``(..., 4)`` unit quaternions.
        t: weights broadcasting to ``(...)``.
    """
    t = torch.as_tensor(t, dtype=p.dtype, device=p.device)
    delta = quat_canonical(quat_conj_mul(p, q))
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
