"""Quaternion algebra and forward kinematics on CasADi symbols (w, x, y, z; column vectors)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from refm_opt.skeleton import Skeleton


def qmul(a, b):
    """Hamilton product of (4, 1) CasADi quaternions (``b`` applied first)."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return ca.vertcat(
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def qrotate(q, v):
    """Rotate the (3, 1) vector ``v`` by the (4, 1) unit quaternion ``q``."""
    w, u = q[0], q[1:4]
    t = 2.0 * ca.cross(u, v)
    return v + w * t + ca.cross(u, t)


def fk_symbolic(skeleton: Skeleton, q, root) -> tuple[list, list]:
    """World positions ((3, 1) each) and rotations ((4, 1) each) of every joint from symbols ``q`` (4J) and ``root`` (3)."""
    pos, rot = [root], [q[0:4]]
    for j in range(1, skeleton.num_joints):
        p = int(skeleton.parents[j])
        rot.append(qmul(rot[p], q[4 * j:4 * j + 4]))
        pos.append(pos[p] + qrotate(rot[p], ca.DM(skeleton.offsets[j])))
    return pos, rot


def fk_function(skeleton: Skeleton, joints: np.ndarray | None = None) -> ca.Function:
    """One frame of forward kinematics: ``fk(q[4J], root[3]) -> pos[3M]`` for the M rows of ``joints``.

    ``q`` stacks the local unit quaternions joint by joint; positions of the
    joints in ``joints`` (default all) are stacked in that order.
    """
    J = skeleton.num_joints
    q = ca.SX.sym("q", 4 * J)
    root = ca.SX.sym("root", 3)
    pos, _ = fk_symbolic(skeleton, q, root)
    sel = range(J) if joints is None else [int(j) for j in joints]
    return ca.Function("fk", [q, root], [ca.vertcat(*[pos[j] for j in sel])], ["q", "root"], ["pos"])
