"""NVIDIA Warp kernels of one MLS-MPM substep for a batch of 2-D dough cells.

One substep = ``p2g`` (deformation update, von Mises plasticity on the Hencky strain, fixed-corotated stress,
scatter of mass and momentum with quadratic B-splines) -> ``grid_update`` (gravity, damping, fingertip and table
contacts with Coulomb friction; also clears the scatter buffers for the next substep) -> ``g2p`` (gather of
velocity and the affine field C, advection). The same kernels run on "cpu" and "cuda"; every array carries a
leading environment axis, so a single cell is a batch of one. ``lerobot_dough.sim.reference`` holds the same
substep in NumPy for the tests.
"""

from __future__ import annotations

import warp as wp

# Warnings and errors only: no start-up greeting and no per-module load times (``log_level`` is what newer
# Warp versions read instead of ``config.quiet``).
wp.config.log_level = wp.LOG_WARNING


def _init_warp() -> None:
    """``wp.init()`` without the native driver probe's line on a machine with no NVIDIA driver.

    Warp's C++ start-up writes "Could not find or load the NVIDIA CUDA driver" straight to file descriptor 2 in
    every process that touches it (each worker of a command); the CPU simulator needs no driver, so that line
    is dropped and anything else the start-up writes is passed on.
    """
    import os
    import sys
    import tempfile

    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        text = captured.read().decode(errors="replace")
    kept = [line for line in text.splitlines(keepends=True) if _NO_DRIVER not in line]
    if kept:
        sys.stderr.write("".join(kept))


#: The one start-up line :func:`_init_warp` drops.
_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"
_init_warp()
# the simulator needs no gradients: skipping the adjoint code halves the kernels' compile time
wp.set_module_options({"enable_backward": False})

#: Grid nodes of padding around the field of view (walls live there; the quadratic stencil needs >= 2).
GRID_PAD = 3


@wp.struct
class SimParams:
    dx: float
    inv_dx: float
    dt: float
    origin: wp.vec2  # world position of grid node (0, 0)
    width: float  # field of view width (walls at y = 0 and y = width)
    height: float  # simulated height above the table (ceiling)
    mu: float
    lam: float
    yield_strain: float  # yield_stress / (2 mu): von Mises radius on the deviatoric Hencky strain
    p_vol: float  # initial particle volume (area, m^2)
    gravity: float
    table_friction: float
    finger_friction: float
    motion_decay: float  # velocity factor per substep while moving: exp(-motion_damping dt)
    settle_decay: float  # ... while settling
    skin: float  # fingertip contact skin, metres
    push_out: float  # rate (1/s) at which material inside a fingertip is pushed out through its surface
    max_push: float  # cap of that push-out velocity (m/s)
    min_mass: float  # grid nodes lighter than this count as empty
    max_speed: float  # grid speed cap (m/s), a fraction of dx / dt


@wp.func
def plastic_projection(f: wp.mat22, yield_strain: float) -> wp.mat22:
    """Closed-form 2x2 SVD, then project the Hencky strain's deviatoric part onto the von Mises ball."""
    a = f[0, 0]
    b = f[0, 1]
    c = f[1, 0]
    d = f[1, 1]
    e_ = (a + d) * 0.5
    f_ = (a - d) * 0.5
    g_ = (c + b) * 0.5
    h_ = (c - b) * 0.5
    q = wp.sqrt(e_ * e_ + h_ * h_)
    r = wp.sqrt(f_ * f_ + g_ * g_)
    s1 = wp.max(q + r, 1.0e-4)
    s2 = wp.max(q - r, 1.0e-4)
    e1 = wp.log(s1)
    e2 = wp.log(s2)
    mean = (e1 + e2) * 0.5
    d1 = e1 - mean
    d2 = e2 - mean
    norm = wp.sqrt(d1 * d1 + d2 * d2)
    excess = norm - yield_strain
    if excess <= 0.0:
        return f
    # the singular vectors are only needed for particles that yield (most are elastic in a substep)
    a1 = wp.atan2(g_, f_)
    a2 = wp.atan2(h_, e_)
    theta = (a2 - a1) * 0.5
    phi = (a2 + a1) * 0.5
    k = excess / norm
    s1 = wp.exp(e1 - k * d1)
    s2 = wp.exp(e2 - k * d2)
    cu = wp.cos(phi)
    su = wp.sin(phi)
    cv = wp.cos(theta)
    sv = wp.sin(theta)
    u = wp.mat22(cu, -su, su, cu)
    vt = wp.mat22(cv, -sv, sv, cv)
    return u * wp.mat22(s1, 0.0, 0.0, s2) * vt


@wp.func
def polar_rotation(f: wp.mat22) -> wp.mat22:
    """Rotation factor R of the polar decomposition F = R S (closed form in 2-D)."""
    # cos/sin of atan2(t, s) directly: (s, t) / |(s, t)| (no trigonometry)
    s = f[0, 0] + f[1, 1]
    t = f[1, 0] - f[0, 1]
    norm = wp.sqrt(s * s + t * t)
    cs = 1.0
    sn = 0.0
    if norm > 0.0:
        cs = s / norm
        sn = t / norm
    return wp.mat22(cs, -sn, sn, cs)


@wp.func
def bspline_weights(fx: float) -> wp.vec3:
    return wp.vec3(
        0.5 * (1.5 - fx) * (1.5 - fx), 0.75 - (fx - 1.0) * (fx - 1.0), 0.5 * (fx - 0.5) * (fx - 0.5)
    )


@wp.func
def p2g_particle(
    p: SimParams,
    e: int,
    i: int,
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    C: wp.array2d(dtype=wp.mat22),
    F: wp.array2d(dtype=wp.mat22),
    mass: wp.array2d(dtype=float),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec2),
):
    """Deformation update, plasticity, stress and the scatter of one particle (mass > 0)."""
    m = mass[e, i]
    xg = (x[e, i] - p.origin) * p.inv_dx
    bx = int(xg[0] - 0.5)
    by = int(xg[1] - 0.5)
    fx = xg[0] - float(bx)
    fy = xg[1] - float(by)
    wx = bspline_weights(fx)
    wy = bspline_weights(fy)
    cp = C[e, i]
    fnew = (wp.identity(n=2, dtype=float) + p.dt * cp) * F[e, i]
    fnew = plastic_projection(fnew, p.yield_strain)
    F[e, i] = fnew
    j = wp.determinant(fnew)
    r = polar_rotation(fnew)
    stress = 2.0 * p.mu * (fnew - r) * wp.transpose(fnew) + wp.identity(n=2, dtype=float) * (
        p.lam * j * (j - 1.0)
    )
    affine = (-p.dt * p.p_vol * 4.0 * p.inv_dx * p.inv_dx) * stress + m * cp
    mv = m * v[e, i]
    for a in range(3):
        for b in range(3):
            w = wx[a] * wy[b]
            dpos = wp.vec2((float(a) - fx) * p.dx, (float(b) - fy) * p.dx)
            wp.atomic_add(grid_mv, e, bx + a, by + b, w * (mv + affine * dpos))
            wp.atomic_add(grid_m, e, bx + a, by + b, w * m)


@wp.kernel
def p2g(
    p: SimParams,
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    C: wp.array2d(dtype=wp.mat22),
    F: wp.array2d(dtype=wp.mat22),
    mass: wp.array2d(dtype=float),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec2),
    grip_prev: wp.array2d(dtype=int),
    grip_cur: wp.array2d(dtype=int),
):
    e, i = wp.tid()
    if i == 0:
        # inner-face contacts of the last substep become the grip state of this one
        for f in range(2):
            grip_prev[e, f] = grip_cur[e, f]
            grip_cur[e, f] = 0
    if mass[e, i] <= 0.0:
        return
    p2g_particle(p, e, i, x, v, C, F, mass, grid_m, grid_mv)


@wp.func
def box_contact(
    pos: wp.vec2, vel: wp.vec2, centre: wp.vec2, half: wp.vec2, tool_vel: wp.vec2, p: SimParams
) -> wp.vec3:
    """Coulomb contact of a grid velocity with a moving rigid fingertip box: returns (new vy, new vz, touched).

    A fingertip pressed onto the table seals against it (the box is extended below the surface), so a closed
    blade pushes all dough aside instead of trapping a film under it. Nodes inside the box get a separating
    velocity proportional to their depth, which pushes trapped material out and loads the friction.
    """
    lo = centre[1] - half[1]
    if lo <= p.skin:
        top = centre[1] + half[1]
        bottom = p.origin[1]
        centre = wp.vec2(centre[0], 0.5 * (top + bottom))
        half = wp.vec2(half[0], 0.5 * (top - bottom))
    rel = pos - centre
    qx = wp.abs(rel[0]) - half[0]
    qy = wp.abs(rel[1]) - half[1]
    ox = wp.max(qx, 0.0)
    oy = wp.max(qy, 0.0)
    sdf = wp.sqrt(ox * ox + oy * oy) + wp.min(wp.max(qx, qy), 0.0)
    if sdf >= p.skin:
        return wp.vec3(vel[0], vel[1], 0.0)
    n = wp.vec2(0.0, 0.0)
    if qx > 0.0 or qy > 0.0:
        n = wp.normalize(wp.vec2(ox * wp.sign(rel[0]), oy * wp.sign(rel[1])))
    elif qx > qy:
        n = wp.vec2(wp.sign(rel[0]), 0.0)
    else:
        n = wp.vec2(0.0, wp.sign(rel[1]))
    vrel = vel - tool_vel
    vn = wp.dot(vrel, n)
    target = wp.min(wp.max(-sdf, 0.0) * p.push_out, p.max_push)
    out = vel
    if vn < target:
        t = vrel - vn * n
        tn = wp.length(t)
        if tn > 1.0e-12:
            t = t * wp.max(0.0, 1.0 - p.finger_friction * (target - vn) / tn)
        out = tool_vel + t + target * n
    return wp.vec3(out[0], out[1], 1.0)


@wp.func
def grid_node(
    p: SimParams,
    e: int,
    i: int,
    j: int,
    step: int,
    tools: wp.array3d(dtype=float),
    n_frames: wp.array(dtype=int),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec2),
    grid_v: wp.array3d(dtype=wp.vec2),
    contact: wp.array(dtype=int),
    grip_cur: wp.array2d(dtype=int),
    grip_prev: wp.array2d(dtype=int),
):
    """Grid update of one node: gravity, damping, fingertips, grip, table, walls; clears the scatter buffers."""
    m = grid_m[e, i, j]
    mv = grid_mv[e, i, j]
    # clear the scatter buffers for the next substep (saves two memset launches per substep)
    grid_m[e, i, j] = 0.0
    grid_mv[e, i, j] = wp.vec2(0.0, 0.0)
    if m <= p.min_mass:
        # empty (or numerically empty: a far stencil tail) nodes carry no velocity
        grid_v[e, i, j] = wp.vec2(0.0, 0.0)
        return
    vel = mv / m
    # CFL guard: nodes at the thin edge of the particles' support can get a huge mv / m from stressed particles
    speed = wp.length(vel)
    if speed > p.max_speed:
        vel = vel * (p.max_speed / speed)
    vel = vel + wp.vec2(0.0, -p.gravity * p.dt)
    last = n_frames[e]
    k = wp.min(step, last)
    if step >= last:
        vel = vel * p.settle_decay
    else:
        vel = vel * p.motion_decay
    pos = p.origin + wp.vec2(float(i), float(j)) * p.dx
    # Grip: the two finger groups face each other with material between them and are not opening. While both
    # inner faces touched dough in the last substep, contact there is sticky (the real gripper keeps its grip
    # force; a kinematic finger would otherwise lose contact as the squeezed dough springs back).
    lc = wp.vec2(tools[e, k, 0], tools[e, k, 1])
    lh = wp.vec2(tools[e, k, 2], tools[e, k, 3])
    rc = wp.vec2(tools[e, k, 6], tools[e, k, 7])
    rh = wp.vec2(tools[e, k, 8], tools[e, k, 9])
    left_face = lc[0] + lh[0]
    right_face = rc[0] - rh[0]
    opening = tools[e, k, 10] - tools[e, k, 4]
    can_grip = right_face - left_face >= 2.0 * p.dx and opening <= 1.0e-6
    in_span = pos[1] >= lc[1] - lh[1] - p.skin and pos[1] <= lc[1] + lh[1]
    near_left = can_grip and in_span and pos[0] >= left_face - p.dx and pos[0] <= left_face + p.dx
    near_right = can_grip and in_span and pos[0] <= right_face + p.dx and pos[0] >= right_face - p.dx
    if near_left:
        grip_cur[e, 0] = 1
    if near_right:
        grip_cur[e, 1] = 1
    gripping = grip_prev[e, 0] > 0 and grip_prev[e, 1] > 0
    for f in range(2):
        o = f * 6
        centre = wp.vec2(tools[e, k, o + 0], tools[e, k, o + 1])
        half = wp.vec2(tools[e, k, o + 2], tools[e, k, o + 3])
        tvel = wp.vec2(tools[e, k, o + 4], tools[e, k, o + 5])
        res = box_contact(pos, vel, centre, half, tvel, p)
        vel = wp.vec2(res[0], res[1])
        if res[2] > 0.0:
            wp.atomic_max(contact, e, 1)
        if gripping and ((f == 0 and near_left) or (f == 1 and near_right)):
            vel = tvel
    # table (z <= 0) with the foil's Coulomb friction
    if pos[1] <= 0.0 and vel[1] < 0.0:
        vn = vel[1]
        vt = vel[0]
        avt = wp.abs(vt)
        if avt > 1.0e-12:
            vt = vt * wp.max(0.0, 1.0 + p.table_friction * vn / avt)
        vel = wp.vec2(vt, 0.0)
    # invisible walls at the image borders and the ceiling (frictionless)
    if pos[0] <= 0.0 and vel[0] < 0.0:
        vel = wp.vec2(0.0, vel[1])
    if pos[0] >= p.width and vel[0] > 0.0:
        vel = wp.vec2(0.0, vel[1])
    if pos[1] >= p.height and vel[1] > 0.0:
        vel = wp.vec2(vel[0], 0.0)
    grid_v[e, i, j] = vel


@wp.kernel
def grid_update(
    p: SimParams,
    step: int,
    tools: wp.array3d(dtype=float),
    n_frames: wp.array(dtype=int),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec2),
    grid_v: wp.array3d(dtype=wp.vec2),
    contact: wp.array(dtype=int),
    grip_cur: wp.array2d(dtype=int),
    grip_prev: wp.array2d(dtype=int),
):
    e, i, j = wp.tid()
    grid_node(p, e, i, j, step, tools, n_frames, grid_m, grid_mv, grid_v, contact, grip_cur, grip_prev)


@wp.func
def g2p_particle(
    p: SimParams,
    e: int,
    i: int,
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    C: wp.array2d(dtype=wp.mat22),
    grid_v: wp.array3d(dtype=wp.vec2),
) -> float:
    """Gather and advection of one particle (mass > 0); returns the speed at which it actually moved.

    That speed (not |v|) is what the settling criterion watches: particles pinned at the table or a wall keep a
    small grid velocity into it that never moves them and would otherwise keep the settling phase running.
    """
    xg = (x[e, i] - p.origin) * p.inv_dx
    bx = int(xg[0] - 0.5)
    by = int(xg[1] - 0.5)
    fx = xg[0] - float(bx)
    fy = xg[1] - float(by)
    wx = bspline_weights(fx)
    wy = bspline_weights(fy)
    nv = wp.vec2(0.0, 0.0)
    nc = wp.mat22(0.0, 0.0, 0.0, 0.0)
    for a in range(3):
        for b in range(3):
            w = wx[a] * wy[b]
            gv = grid_v[e, bx + a, by + b]
            dpos = wp.vec2(float(a) - fx, float(b) - fy)
            nv = nv + w * gv
            nc = nc + (4.0 * p.inv_dx * w) * wp.outer(gv, dpos)
    v[e, i] = nv
    C[e, i] = nc
    old = x[e, i]
    nx = old + p.dt * nv
    nx = wp.vec2(wp.clamp(nx[0], 0.0, p.width), wp.clamp(nx[1], 0.0, p.height))
    x[e, i] = nx
    return wp.length(nx - old) / p.dt


@wp.kernel
def g2p(
    p: SimParams,
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    C: wp.array2d(dtype=wp.mat22),
    mass: wp.array2d(dtype=float),
    grid_v: wp.array3d(dtype=wp.vec2),
    max_speed: wp.array(dtype=float),
):
    e, i = wp.tid()
    if mass[e, i] <= 0.0:
        return
    wp.atomic_max(max_speed, e, g2p_particle(p, e, i, x, v, C, grid_v))


# --- serial path -------------------------------------------------------------------------------------------
# Warp's CPU backend runs a launch's threads one after another, and at this problem size the Python cost of a
# launch is comparable to the work. So on CPU a whole step (every simulated substep of the motion plus the
# settling phase with its convergence checks) runs in ONE launch with one thread per environment, built from the
# same per-particle / per-node functions as the parallel kernels above (same arithmetic, same order). Its grid
# pass only visits the nodes that received mass (plus those of the previous substep, to clear them), which is
# exact: every other node is empty and carries no velocity.

#: Step index of the settling phase: beyond every motion, so the tool rests at its final pose.
SETTLE_STEP = wp.constant(2**30)
#: Empty region marker (no node scattered yet).
EMPTY_LO = wp.constant(1 << 20)


@wp.func
def serial_substep(
    p: SimParams,
    e: int,
    step: int,
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    C: wp.array2d(dtype=wp.mat22),
    F: wp.array2d(dtype=wp.mat22),
    mass: wp.array2d(dtype=float),
    n_particles: wp.array(dtype=int),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec2),
    grid_v: wp.array3d(dtype=wp.vec2),
    tools: wp.array3d(dtype=float),
    n_frames: wp.array(dtype=int),
    contact: wp.array(dtype=int),
    grip_prev: wp.array2d(dtype=int),
    grip_cur: wp.array2d(dtype=int),
    region: wp.array2d(dtype=int),
) -> float:
    """One substep of env ``e`` (p2g -> grid -> g2p) on the active region; returns the max particle speed."""
    for f in range(2):
        grip_prev[e, f] = grip_cur[e, f]
        grip_cur[e, f] = 0
    n = n_particles[e]
    lo_i = int(EMPTY_LO)
    lo_j = int(EMPTY_LO)
    hi_i = int(-1)  # noqa: UP018, RUF046 (Warp: mutable in a loop)
    hi_j = int(-1)  # noqa: UP018, RUF046 (Warp: mutable in a loop)
    for i in range(n):
        if mass[e, i] > 0.0:
            xg = (x[e, i] - p.origin) * p.inv_dx
            bx = int(xg[0] - 0.5)
            by = int(xg[1] - 0.5)
            lo_i = wp.min(lo_i, bx)
            lo_j = wp.min(lo_j, by)
            hi_i = wp.max(hi_i, bx + 2)
            hi_j = wp.max(hi_j, by + 2)
            p2g_particle(p, e, i, x, v, C, F, mass, grid_m, grid_mv)
    # nodes of the last substep's region that got no mass now must be cleared too: visit the union
    i0 = wp.min(lo_i, region[e, 0])
    j0 = wp.min(lo_j, region[e, 1])
    i1 = wp.max(hi_i, region[e, 2])
    j1 = wp.max(hi_j, region[e, 3])
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            grid_node(
                p, e, i, j, step, tools, n_frames, grid_m, grid_mv, grid_v, contact, grip_cur, grip_prev
            )
    region[e, 0] = lo_i
    region[e, 1] = lo_j
    region[e, 2] = hi_i
    region[e, 3] = hi_j
    speed = float(0.0)  # noqa: UP018 (Warp: mutable in a loop)
    for i in range(n):
        if mass[e, i] > 0.0:
            speed = wp.max(speed, g2p_particle(p, e, i, x, v, C, grid_v))
    return speed


@wp.kernel
def substep_serial(
    p: SimParams,
    step: int,
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    C: wp.array2d(dtype=wp.mat22),
    F: wp.array2d(dtype=wp.mat22),
    mass: wp.array2d(dtype=float),
    n_particles: wp.array(dtype=int),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec2),
    grid_v: wp.array3d(dtype=wp.vec2),
    tools: wp.array3d(dtype=float),
    n_frames: wp.array(dtype=int),
    contact: wp.array(dtype=int),
    grip_prev: wp.array2d(dtype=int),
    grip_cur: wp.array2d(dtype=int),
    region: wp.array2d(dtype=int),
    max_speed: wp.array(dtype=float),
):
    """A single substep per env (used by the tests to compare the serial path with the reference)."""
    e = wp.tid()
    speed = serial_substep(p, e, step, x, v, C, F, mass, n_particles, grid_m, grid_mv, grid_v, tools, n_frames,
                           contact, grip_prev, grip_cur, region)  # fmt: skip
    max_speed[e] = wp.max(max_speed[e], speed)


@wp.kernel
def simulate_step(
    p: SimParams,
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    C: wp.array2d(dtype=wp.mat22),
    F: wp.array2d(dtype=wp.mat22),
    mass: wp.array2d(dtype=float),
    n_particles: wp.array(dtype=int),
    grid_m: wp.array3d(dtype=float),
    grid_mv: wp.array3d(dtype=wp.vec2),
    grid_v: wp.array3d(dtype=wp.vec2),
    tools: wp.array3d(dtype=float),
    n_frames: wp.array(dtype=int),
    modes: wp.array2d(dtype=int),
    settle_max: wp.array(dtype=int),
    settle_every: int,
    settle_speed: float,
    contact: wp.array(dtype=int),
    grip_prev: wp.array2d(dtype=int),
    grip_cur: wp.array2d(dtype=int),
    region: wp.array2d(dtype=int),
    counts: wp.array2d(dtype=int),
    max_speed: wp.array(dtype=float),
):
    """A whole step of env ``e``: the motion frames, then the settling phase.

    ``modes[e, k]`` per motion frame: 0 = kinematic (tool far from the dough at rest), 1 = simulate,
    2 = simulate while the dough still moves (an env whose last settling hit its cap; checked every
    ``settle_every`` such substeps). Settling runs up to ``settle_max[e]`` substeps until the last substep of a
    block of ``settle_every`` is slower than ``settle_speed``. ``counts[e]`` = (motion substeps simulated,
    settling substeps, settled flag).
    """
    e = wp.tid()
    last = n_frames[e]
    simulated = int(0)  # noqa: UP018, RUF046 (Warp: mutable in a loop)
    near = int(0)  # noqa: UP018, RUF046 (Warp: mutable in a loop)
    moving = int(1)  # noqa: UP018, RUF046 (Warp: mutable in a loop)
    since = int(0)  # noqa: UP018, RUF046 (Warp: mutable in a loop)
    speed = float(0.0)  # noqa: UP018 (Warp: mutable in a loop)
    for k in range(last):
        mode = modes[e, k]
        if mode == 1 or (mode == 2 and moving == 1):
            speed = serial_substep(p, e, k, x, v, C, F, mass, n_particles, grid_m, grid_mv, grid_v, tools,
                                   n_frames, contact, grip_prev, grip_cur, region)  # fmt: skip
            simulated += 1
            if mode == 1:
                near = 1
            else:
                since += 1
                if since >= settle_every:
                    since = 0
                    if speed < settle_speed:
                        moving = 0
    cap = settle_max[e]
    settled = int(0)  # noqa: UP018, RUF046 (Warp: mutable in a loop)
    if near == 0 and moving == 0:
        # the dough came to rest during a motion that never came near it: nothing left to settle
        cap = 0
        settled = 1
    done = int(0)  # noqa: UP018, RUF046 (Warp: mutable in a loop)
    while done < cap and settled == 0:
        speed = serial_substep(p, e, SETTLE_STEP, x, v, C, F, mass, n_particles, grid_m, grid_mv, grid_v, tools,
                               n_frames, contact, grip_prev, grip_cur, region)  # fmt: skip
        done += 1
        if (done % settle_every == 0 or done == cap) and speed < settle_speed:
            settled = 1
    counts[e, 0] = simulated
    counts[e, 1] = done
    counts[e, 2] = settled
    max_speed[e] = speed


@wp.kernel
def bounds(
    x: wp.array2d(dtype=wp.vec2),
    mass: wp.array2d(dtype=float),
    lo: wp.array2d(dtype=float),
    hi: wp.array2d(dtype=float),
):
    """Per-environment bounding box of the dough (for kinematic tool motion away from it)."""
    e, i = wp.tid()
    if mass[e, i] <= 0.0:
        return
    xi = x[e, i]
    wp.atomic_min(lo, e, 0, xi[0])
    wp.atomic_min(lo, e, 1, xi[1])
    wp.atomic_max(hi, e, 0, xi[0])
    wp.atomic_max(hi, e, 1, xi[1])
