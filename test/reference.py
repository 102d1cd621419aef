"""Obvious, slow reference implementations of the paper's laws (for the tests only)."""
from __future__ import annotations

import math

import numpy as np

from atom_previz.engine.model import RULE_ALL, RULE_EXCEPT_BONDED, RULE_NONE


def fb(ci, ck, r, linear=False):
    """Eq. 3 on atom i: (c_k - c_i)(1 - r^2/|c_k - c_i|^2); linear: (c_k - c_i)(1 - r/|c_k - c_i|)."""
    d = ck - ci
    d2 = float(d @ d)
    return d * (1.0 - r / np.sqrt(d2)) if linear else d * (1.0 - r * r / d2)


def fc(ci, ck):
    """Eq. 4: min{0, fb(i, 2, k)} - only the coefficient's sign decides."""
    d = ck - ci
    d2 = float(d @ d)
    c = 1.0 - 4.0 / d2
    return d * min(0.0, c)


def allowed_pairs(model) -> list[tuple[int, int]]:
    """Every pair (i < k) the scene lets collide, by brute force over all pairs."""
    bonded = {(min(int(a), int(b)), max(int(a), int(b))) for a, b in model.bonds}
    explicit = {(min(int(a), int(b)), max(int(a), int(b))) for a, b in model.pairs}
    out = []
    n = model.n_atoms
    for i in range(n):
        for k in range(i + 1, n):
            gi, gk = model.group[i], model.group[k]
            rule = model.rule[gi, gk]
            ok = False
            if rule != RULE_NONE:
                ok = True
                if gi == gk and abs(int(model.group_index[i]) - int(model.group_index[k])) < model.self_gap[gi]:
                    ok = False
                if rule == RULE_EXCEPT_BONDED and (i, k) in bonded:
                    ok = False
                assert rule in (RULE_ALL, RULE_EXCEPT_BONDED)
            if ok or (i, k) in explicit:
                out.append((i, k))
    return out


def impulses(model, x, pairs=None) -> np.ndarray:
    """Sum of bond and collision impulses per tick on every atom, pair by pair (numpy over pairs)."""
    pairs = allowed_pairs(model) if pairs is None else pairs
    j = np.zeros_like(x)
    b = np.asarray(model.bonds, dtype=np.int64).reshape(-1, 2)
    d = x[b[:, 1]] - x[b[:, 0]]
    d2 = (d * d).sum(axis=1)
    r = model.bond_rest
    coef = np.where(model.bond_law == 1, 1.0 - r / np.sqrt(d2), 1.0 - r * r / d2)  # Eq. 3 / linear
    np.add.at(j, b[:, 0], coef[:, None] * d)
    np.add.at(j, b[:, 1], -coef[:, None] * d)  # fb(k, r, i) = -fb(i, r, k)
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    d = x[p[:, 1]] - x[p[:, 0]]
    coef = np.minimum(0.0, 1.0 - 4.0 / (d * d).sum(axis=1))  # Eq. 4
    np.add.at(j, p[:, 0], coef[:, None] * d)
    np.add.at(j, p[:, 1], -coef[:, None] * d)
    return j


def plane_impulses(model, x) -> np.ndarray:
    """Each plane's impulse per tick on every atom in front of it (s > 0): Eq. 4 from the atom's mirror image
    c - 2 s n, as if the plane held it."""
    j = np.zeros_like(x)
    for p, n in zip(model.plane_point, model.plane_normal):
        for i in range(x.shape[0]):
            s = float((x[i] - p) @ n)
            if s > 0:
                j[i] += fc(x[i], x[i] - 2.0 * s * n)
    return j


def paper_step(model, x, v, pairs):
    """Appendix A's Atom::move() after summing impulses: v += j; c += tick * v. Planes add their impulses;
    fixed atoms (model.fixed) stay where they are, at zero velocity."""
    j = impulses(model, x, pairs) - model.damping[:, None] * v
    if model.plane_point.shape[0]:
        j = j + plane_impulses(model, x)
    vn = v + j + model.tau * model.gravity
    xn = x + model.tau * vn
    if model.fixed.any():
        xn[model.fixed] = x[model.fixed]
        vn[model.fixed] = 0.0
    return xn, vn


def best_rotation(p, q):
    """Horn's quaternion method: the proper rotation R minimising sum |R (p_i - p̄) - (q_i - q̄)|^2, as the
    unit quaternion (x, y, z, w) of the largest eigenvalue of Horn's symmetric 4x4 matrix (no SVD, no
    reflection to fix). One atom set, a loop over atoms."""
    p = np.asarray(p, dtype=np.float64) - np.mean(p, axis=0)
    q = np.asarray(q, dtype=np.float64) - np.mean(q, axis=0)
    s = np.zeros((3, 3))
    for a, b in zip(p, q):
        s += np.outer(a, b)
    (sxx, sxy, sxz), (syx, syy, syz), (szx, szy, szz) = s
    n = np.array([[sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
                  [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
                  [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
                  [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz]])
    w, x, y, z = np.linalg.eigh(n)[1][:, -1]  # Horn orders the quaternion (w, x, y, z)
    r = np.array([[w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])
    return r


def motor_forces(motors, x, v, dt):
    """The joint motors' forces at (x, v), written out plainly from engine/motors' docstring: each joint's
    position from Kabsch frames (numpy SVD) and rate from fitted spins (engine/joints), its mode's effort (PID
    with gravity balance, evaluated at the end of the step; the limit stop; the effort limit), the carried
    atoms pushed as a rigid turn about the axis and the rest by the opposite rigid field. Returns
    (forces, efforts, positions); reads motors' data and a copy of its state (the integrals advance there)."""
    from atom_previz.engine.joints import JointReader

    d, st = motors.data, motors.state
    reader = JointReader(motors.joints, np.zeros((x.shape[0], 3)))
    reader.ref = [d.body_ref[d.body_start[b]:d.body_start[b + 1]] for b in range(len(reader.bodies))]
    reader.last = st.q.copy()
    frames = reader.frames(x)
    q = reader.positions(x, frames)
    qd = reader.velocities(x, v, frames)
    out = np.zeros_like(x)
    efforts = np.zeros(len(motors.joints))
    integral = st.integral.copy()
    target = st.target.copy()
    for i, j in enumerate(motors.joints):
        rp, tp = frames[reader.sides[i][0]]
        axis, point = rp @ j.axis, rp @ j.point + tp
        carried, rest = motors.carried(i), motors.reaction(i)
        rate = st.rate[i]
        if d.leader[i] >= 0:
            target[i], rate = d.mult[i] * q[d.leader[i]] + d.offset[i], d.mult[i] * qd[d.leader[i]]
        dc = x[carried] - point
        if j.type == "prismatic":
            push = np.tile(axis, (len(carried), 1)) / len(carried)
            inertia = float(len(carried))
        else:
            perp = dc - np.outer(dc @ axis, axis)
            inertia = float((perp ** 2).sum())
            push = np.cross(axis, dc) / inertia
        force, torque = push.sum(axis=0), np.cross(x[carried], push).sum(axis=0)
        pull = np.zeros((len(rest), 3))
        if len(rest):  # a floating robot: the opposite rigid field on the parent's side
            centroid = x[rest].mean(axis=0)
            dr = x[rest] - centroid
            tensor = (dr ** 2).sum() * np.eye(3) - dr.T @ dr
            b = np.linalg.lstsq(tensor, np.cross(centroid, force) - torque, rcond=1e-12)[0]
            pull = np.cross(b, dr) - force / len(rest)
        back = 1.0 / d.side_inertia[i] * d.unit[i] if d.side_inertia[i] > 0 else 0.0
        compliance = (1.0 / inertia + (0.0 if d.parent_fixed[i] else back)) / d.unit[i]

        def stable(e, r, kp=d.kp[i], kd=d.kd[i], c=compliance):
            return (-kp * (e + dt * r) - kd * r) / (1 + (kp * dt * dt + kd * dt) * c)

        mode = int(st.mode[i])
        tau = 0.0
        if mode in (1, 2):
            if mode == 2:
                target[i] = min(max(target[i] + rate * dt, d.lower[i]), d.upper[i])
            e = q[i] - target[i]
            cap = d.limit[i] / d.ki[i]
            integral[i] = min(max(integral[i] + e * dt, -cap), cap)
            if j.type == "prismatic":
                balance = -len(carried) * float(axis @ d.gravity)
            else:
                balance = -float(axis @ np.cross(dc, d.gravity).sum(axis=0))
            tau = stable(e, qd[i] - rate) - d.ki[i] * integral[i] + balance
        elif mode == 3:
            tau = st.command[i]
        tau = min(max(tau, -d.limit[i]), d.limit[i])
        if q[i] < d.lower[i] or q[i] > d.upper[i]:  # the end stop: 20 times stiffer, beyond the limit
            e = q[i] - (d.lower[i] if q[i] < d.lower[i] else d.upper[i])
            tau += stable(e, qd[i], kp=20 * d.kp[i], kd=math.sqrt(20) * d.kd[i])
        efforts[i] = tau
        out[carried] += tau * push
        out[rest] += tau * pull
    return out, efforts, q
