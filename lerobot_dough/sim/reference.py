"""A plain NumPy (float64) version of ONE MLS-MPM substep of one environment, mirroring ``kernels.py``.

It is deliberately written independently of Warp (vectorised NumPy, ``np.linalg.svd`` for the plasticity) so that
the tests can check the Warp kernels against it: same inputs, close outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RefParams:
    """The scalar parameters of a substep (the same values as ``kernels.SimParams``)."""

    dx: float
    dt: float
    origin: tuple[float, float]
    width: float
    height: float
    mu: float
    lam: float
    yield_strain: float
    p_vol: float
    gravity: float
    table_friction: float
    finger_friction: float
    motion_decay: float
    settle_decay: float
    skin: float
    push_out: float
    max_push: float
    min_mass: float
    max_speed: float

    @classmethod
    def from_warp(cls, p: object) -> RefParams:
        names = cls.__dataclass_fields__
        vals = {n: getattr(p, n) for n in names}
        vals["origin"] = (float(vals["origin"][0]), float(vals["origin"][1]))
        return cls(**{k: (v if k == "origin" else float(v)) for k, v in vals.items()})


def _weights(fx: np.ndarray) -> np.ndarray:
    """Quadratic B-spline weights (N, 3) for fractional offsets fx in [0.5, 1.5)."""
    return np.stack([0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2], axis=-1)


def plasticity(f: np.ndarray, yield_strain: float) -> np.ndarray:
    """von Mises return mapping of the deviatoric Hencky strain (volume-preserving), via NumPy's SVD."""
    u, s, vt = np.linalg.svd(f)
    # keep a proper rotation pair (det U = det V = 1) like the closed-form 2x2 decomposition of the kernel
    flip = np.linalg.det(u) * np.linalg.det(vt) < 0
    s = s.copy()
    s[flip, 1] *= -1
    u[flip, :, 1] *= -1
    eps = np.log(np.maximum(s, 1e-4))
    dev = eps - eps.mean(axis=1, keepdims=True)
    norm = np.linalg.norm(dev, axis=1)
    excess = norm - yield_strain
    out = f.copy()
    yielded = excess > 0
    if yielded.any():
        k = (excess[yielded] / norm[yielded])[:, None]
        s_new = np.exp(eps[yielded] - k * dev[yielded])
        out[yielded] = u[yielded] @ (s_new[:, :, None] * vt[yielded])
    return out


def polar_rotation(f: np.ndarray) -> np.ndarray:
    ang = np.arctan2(f[:, 1, 0] - f[:, 0, 1], f[:, 0, 0] + f[:, 1, 1])
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _box_contact(pos, vel, centre, half, tvel, p: RefParams):
    """Vectorised ``kernels.box_contact`` over nodes: returns (new velocities, touched mask)."""
    centre = np.array(centre, dtype=np.float64)
    half = np.array(half, dtype=np.float64)
    if centre[1] - half[1] <= p.skin:
        top, bottom = centre[1] + half[1], p.origin[1]
        centre[1], half[1] = 0.5 * (top + bottom), 0.5 * (top - bottom)
    rel = pos - centre
    q = np.abs(rel) - half
    o = np.maximum(q, 0.0)
    sdf = np.linalg.norm(o, axis=1) + np.minimum(q.max(axis=1), 0.0)
    touched = sdf < p.skin
    outside = (q[:, 0] > 0) | (q[:, 1] > 0)
    n = np.zeros_like(pos)
    with np.errstate(invalid="ignore", divide="ignore"):
        no = o * np.sign(rel)
        ln = np.linalg.norm(no, axis=1, keepdims=True)
        n_out = np.where(ln > 0, no / np.where(ln > 0, ln, 1.0), 0.0)
    n_x = np.stack([np.sign(rel[:, 0]), np.zeros(len(pos))], 1)
    n_y = np.stack([np.zeros(len(pos)), np.sign(rel[:, 1])], 1)
    n = np.where(outside[:, None], n_out, np.where((q[:, 0] > q[:, 1])[:, None], n_x, n_y))
    vrel = vel - tvel
    vn = np.sum(vrel * n, axis=1)
    target = np.minimum(np.maximum(-sdf, 0.0) * p.push_out, p.max_push)
    t = vrel - vn[:, None] * n
    tn = np.linalg.norm(t, axis=1)
    scale = np.where(
        tn > 1e-12, np.maximum(0.0, 1.0 - p.finger_friction * (target - vn) / np.maximum(tn, 1e-30)), 1.0
    )
    new = tvel + t * scale[:, None] + target[:, None] * n
    apply = touched & (vn < target)
    return np.where(apply[:, None], new, vel), touched


def substep(
    p: RefParams,
    x: np.ndarray,
    v: np.ndarray,
    C: np.ndarray,
    F: np.ndarray,
    mass: np.ndarray,
    grid_shape: tuple[int, int],
    tool: np.ndarray,
    settling: bool,
    grip_prev: tuple[bool, bool],
) -> dict[str, np.ndarray]:
    """One substep for one environment. ``tool`` is the packed 12-float frame in use, ``settling`` whether the
    settling damping applies, ``grip_prev`` the inner-face contacts of the previous substep.

    Returns the new particle state and the grid velocities, contact flag and grip flags."""
    x, v, C, F, mass = (np.asarray(a, dtype=np.float64) for a in (x, v, C, F, mass))
    act = mass > 0
    xa, va, Ca, Fa, ma = x[act], v[act], C[act], F[act], mass[act]
    origin = np.array(p.origin)
    nx, nz = grid_shape
    inv_dx = 1.0 / p.dx
    # --- P2G
    xg = (xa - origin) * inv_dx
    base = np.floor(xg - 0.5).astype(np.int64)
    fx = xg - base
    wx, wz = _weights(fx[:, 0]), _weights(fx[:, 1])
    f_new = (np.eye(2) + p.dt * Ca) @ Fa
    f_new = plasticity(f_new, p.yield_strain)
    J = np.linalg.det(f_new)
    R = polar_rotation(f_new)
    stress = (
        2 * p.mu * (f_new - R) @ np.transpose(f_new, (0, 2, 1))
        + np.eye(2) * (p.lam * J * (J - 1))[:, None, None]
    )
    affine = (-p.dt * p.p_vol * 4 * inv_dx * inv_dx) * stress + ma[:, None, None] * Ca
    gm = np.zeros((nx, nz))
    gmv = np.zeros((nx, nz, 2))
    for a in range(3):
        for b in range(3):
            w = wx[:, a] * wz[:, b]
            dpos = np.stack([(a - fx[:, 0]) * p.dx, (b - fx[:, 1]) * p.dx], axis=1)
            mom = ma[:, None] * va + np.einsum("nij,nj->ni", affine, dpos)
            ii, jj = base[:, 0] + a, base[:, 1] + b
            np.add.at(gm, (ii, jj), w * ma)
            np.add.at(gmv, (ii, jj), w[:, None] * mom)
    # --- grid update
    gi, gj = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
    pos = origin + np.stack([gi, gj], axis=-1).reshape(-1, 2) * p.dx
    m = gm.reshape(-1)
    full = m > p.min_mass
    vel = np.zeros((nx * nz, 2))
    vel[full] = gmv.reshape(-1, 2)[full] / m[full, None]
    speed = np.linalg.norm(vel, axis=1)
    fast = speed > p.max_speed
    vel[fast] *= (p.max_speed / speed[fast])[:, None]
    vel[:, 1] -= p.gravity * p.dt
    vel *= p.settle_decay if settling else p.motion_decay
    fr = np.asarray(tool, dtype=np.float64).reshape(2, 6)
    left_face = fr[0, 0] + fr[0, 2]
    right_face = fr[1, 0] - fr[1, 2]
    opening = fr[1, 4] - fr[0, 4]
    can_grip = right_face - left_face >= 2 * p.dx and opening <= 1e-6
    in_span = (pos[:, 1] >= fr[0, 1] - fr[0, 3] - p.skin) & (pos[:, 1] <= fr[0, 1] + fr[0, 3])
    near_l = can_grip & in_span & (pos[:, 0] >= left_face - p.dx) & (pos[:, 0] <= left_face + p.dx)
    near_r = can_grip & in_span & (pos[:, 0] <= right_face + p.dx) & (pos[:, 0] >= right_face - p.dx)
    gripping = grip_prev[0] and grip_prev[1]
    contact = False
    for f, near in ((0, near_l), (1, near_r)):
        vel_new, touched = _box_contact(pos, vel, fr[f, 0:2], fr[f, 2:4], fr[f, 4:6], p)
        vel = vel_new
        contact |= bool(np.any(touched & full))
        if gripping:
            vel = np.where((near & full)[:, None], fr[f, 4:6], vel)
    table = (pos[:, 1] <= 0.0) & (vel[:, 1] < 0.0)
    vt, vn = vel[:, 0], vel[:, 1]
    avt = np.abs(vt)
    scale = np.where(avt > 1e-12, np.maximum(0.0, 1.0 + p.table_friction * vn / np.maximum(avt, 1e-30)), 1.0)
    vel = np.where(table[:, None], np.stack([vt * scale, np.zeros_like(vt)], 1), vel)
    vel[:, 0] = np.where((pos[:, 0] <= 0.0) & (vel[:, 0] < 0.0), 0.0, vel[:, 0])
    vel[:, 0] = np.where((pos[:, 0] >= p.width) & (vel[:, 0] > 0.0), 0.0, vel[:, 0])
    vel[:, 1] = np.where((pos[:, 1] >= p.height) & (vel[:, 1] > 0.0), 0.0, vel[:, 1])
    vel[~full] = 0.0
    grid_v = vel.reshape(nx, nz, 2)
    grip = (bool(np.any(near_l & full)), bool(np.any(near_r & full)))
    # --- G2P
    nv = np.zeros_like(va)
    nc = np.zeros_like(Ca)
    for a in range(3):
        for b in range(3):
            w = wx[:, a] * wz[:, b]
            gv = grid_v[base[:, 0] + a, base[:, 1] + b]
            dpos = np.stack([a - fx[:, 0], b - fx[:, 1]], axis=1)
            nv += w[:, None] * gv
            nc += (4 * inv_dx * w)[:, None, None] * np.einsum("ni,nj->nij", gv, dpos)
    nxp = xa + p.dt * nv
    nxp[:, 0] = np.clip(nxp[:, 0], 0.0, p.width)
    nxp[:, 1] = np.clip(nxp[:, 1], 0.0, p.height)
    out = {k: a.copy() for k, a in (("x", x), ("v", v), ("C", C), ("F", F))}
    out["x"][act], out["v"][act], out["C"][act], out["F"][act] = nxp, nv, nc, f_new
    out["grid_v"] = grid_v
    out["contact"] = np.array(contact)
    out["grip"] = np.array(grip)
    return out
