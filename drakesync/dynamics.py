"""An arm's rigid-body dynamics as recursive algorithms over numeric tables
taken from its `MultibodyPlant`, shared by the native engine's C code
(`codegen`, which traces them into straight-line C) and the exact engine's
torques (`drakesync.exact.torque`, which runs them on NumPy arrays).

The tables (`arm_tables`) hold, per revolute joint in the plant's velocity
order, the parent joint, the pose of the child body in its parent's frame
as R(q) = R0 + cos q Rc + sin q Rs and p(q) = p0 + cos q pc + sin q ps, the
joint's motion subspace S in the child frame, and the spatial inertia of
the child with every body welded to it (mass m, first moment h = m c and
rotational inertia Io about the child frame's origin); bodies welded to
the world carry no dynamics.  Gravity comes from the plant.

On them (Featherstone, Rigid Body Dynamics Algorithms, 2008; spatial
vectors as (angular, linear) pairs of 3-vectors in body coordinates):

    inverse_dynamics   the recursive Newton-Euler algorithm: the rigid-body
                       part of τ = M(q) q̈ + C(q, q̇) q̇ − τ_g(q) (1)
    mass_matrix        the composite-rigid-body algorithm: M(q) of bodies only

and `arm_terms` assembles the terms of (1) and (7) as the native core wants
them, from one pass of the recursions, where

    M(q, s) = s M_rb(q) + diag(ρ),   b(q, q̇, s) = s (C q̇ − τ_g) + D q̇

with s the controller model's mass scale (it scales every body's spatial
inertia, as `arm.make_controller_model` does), ρ the actuators' reflected
inertias and D the joint damping.

The algorithms are written once over "scalars" that support +, − and *:
Python floats (constants, folded where both operands are), NumPy arrays
(one entry per sample) or the C tracer's nodes.  Products with an exact 0
or ±1 are skipped, so the sparsity of a model's frames costs nothing.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from drakesync.errors import RunRefused

# Table entries within this of 0 or ±1 are taken as exactly that (the
# rounding of cos(π/2) = 6e-17 in a frame's rotation), so that they fold.
_SNAP = 1e-15


@dataclasses.dataclass(frozen=True)
class JointTable:
    """One revolute joint and its child body's group (see the module
    docstring); arrays in metres, kilograms and the child frame's axes."""

    parent: int                 # the parent joint's index, −1 for the world
    rotation: np.ndarray        # (3, 3, 3): R0, Rc, Rs of R(q) (child to parent)
    position: np.ndarray        # (3, 3): p0, pc, ps of p(q) (child origin, parent frame)
    motion: np.ndarray          # (6,): S, angular then linear
    mass: float                 # m
    first_moment: np.ndarray    # (3,): h = m c
    inertia: np.ndarray         # (3, 3): Io about the child origin
    damping: float              # N·m·s/rad
    reflected_inertia: float    # kg·m², the actuator's rotor inertia × gear ratio²


@dataclasses.dataclass(frozen=True)
class ArmTables:
    """The numeric tables of an n-joint arm."""

    joints: tuple[JointTable, ...]
    gravity: np.ndarray         # (3,) m/s², in the world frame

    @property
    def n(self) -> int:
        return len(self.joints)

    def digest(self) -> bytes:
        """The tables' numbers as bytes (what the generated code depends on)."""
        parts = [self.gravity]
        for j in self.joints:
            parts += [np.array([j.parent, j.mass, j.damping, j.reflected_inertia], float),
                      j.rotation, j.position, j.motion, j.first_moment, j.inertia]
        return b"".join(np.ascontiguousarray(p, dtype=float).tobytes() for p in parts)


def _snap(array) -> np.ndarray:
    a = np.array(array, dtype=float)
    for value in (0.0, 1.0, -1.0):
        a[np.abs(a - value) < _SNAP] = value
    return a


def _skew(a) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _revolute_tables(X_RF, X_CM, axis):
    """(rotation, position, motion) of a revolute joint whose frame F sits
    at X_RF in the parent group's frame R and whose frame M at X_CM in the
    child C, turning about the unit `axis` (in F and M)."""
    R_RF, p_RF = X_RF.rotation().matrix(), X_RF.translation()
    X_MC = X_CM.inverse()
    R_MC, p_MC = X_MC.rotation().matrix(), X_MC.translation()
    along = np.outer(axis, axis)
    parts = (along, np.eye(3) - along, _skew(axis))     # Rot(a, q) = aaᵀ + cos q (I − aaᵀ) + sin q [a]×
    rotation = np.stack([R_RF @ part @ R_MC for part in parts])
    position = np.stack([R_RF @ part @ p_MC for part in parts])
    position[0] += p_RF
    R_CM = R_MC.T
    motion = np.concatenate([R_CM @ axis, R_CM @ np.cross(axis, p_MC)])
    return _snap(rotation), _snap(position), _snap(motion)


class _Tree:
    """A finalized plant's bodies grouped by welds: each body's group root
    (the world or the child of a movable joint) and its pose there."""

    def __init__(self, plant, context):
        self.plant, self.context = plant, context
        self.inboard = {}
        for joint in _joints(plant):
            self.inboard[int(joint.child_body().index())] = joint

    def root(self, body):
        """The group root of `body`: the nearest body up the tree (itself
        included) that a movable joint moves, else the world."""
        joint = self.inboard.get(int(body.index()))
        while joint is not None and joint.num_velocities() == 0:
            body = joint.parent_body()
            joint = self.inboard.get(int(body.index()))
        return body

    def pose_in_root(self, body):
        """(root, X_RB): the pose of `body` in its group root's frame."""
        root = self.root(body)
        return root, self.plant.CalcRelativeTransform(self.context, root.body_frame(),
                                                      body.body_frame())


def _joints(plant):
    from pydrake.multibody.tree import JointIndex
    return [plant.get_joint(JointIndex(k)) for k in range(plant.num_joints())]


def _group_inertia(tree: _Tree, root) -> tuple[float, np.ndarray, np.ndarray]:
    """(m, h, Io) of every body whose group root is `root`, about root's
    origin in root's frame."""
    from pydrake.multibody.tree import BodyIndex, SpatialInertia
    plant = tree.plant
    total = SpatialInertia.Zero()
    for k in range(1, plant.num_bodies()):
        body = plant.get_body(BodyIndex(k))
        if tree.root(body).index() != root.index():
            continue
        X_RB = plant.CalcRelativeTransform(tree.context, root.body_frame(), body.body_frame())
        M_BBo_R = body.CalcSpatialInertiaInBodyFrame(tree.context).ReExpress(X_RB.rotation())
        total += M_BBo_R.Shift(-X_RB.translation())
    return (total.get_mass(), np.asarray(total.CalcComMoment()),
            np.asarray(total.CalcRotationalInertia().CopyToFullMatrix3()))


def _reflected_inertias(plant) -> dict[int, float]:
    from pydrake.multibody.tree import JointActuatorIndex
    found = {}
    for k in range(plant.num_actuators()):
        actuator = plant.get_joint_actuator(JointActuatorIndex(k))
        found[int(actuator.joint().index())] = actuator.default_reflected_inertia()
    return found


def arm_tables(plant, *, where: str, engine: str, context=None) -> ArmTables:
    """The tables of a finalized double `plant`, its masses and inertias
    those of `context` (None: the plant's defaults).  RunRefused (one line
    naming `where` and the joint) for a joint that is neither revolute nor
    welded (`engine` names who refuses)."""
    context = plant.CreateDefaultContext() if context is None else context
    tree = _Tree(plant, context)
    movable = sorted((j for j in _joints(plant) if j.num_velocities() > 0),
                     key=lambda j: j.velocity_start())
    for joint in movable:
        if joint.type_name() != "revolute":
            raise RunRefused(f"{where}: engine {engine} supports revolute and fixed joints; joint"
                             f" '{joint.name()}' is {joint.type_name()}; use engine: diagram")
    reflected = _reflected_inertias(plant)
    index_of = {int(j.child_body().index()): k for k, j in enumerate(movable)}
    tables = []
    for joint in movable:
        parent_root, X_RP = tree.pose_in_root(joint.parent_body())
        X_RF = X_RP @ joint.frame_on_parent().GetFixedPoseInBodyFrame()
        X_CM = joint.frame_on_child().GetFixedPoseInBodyFrame()
        rotation, position, motion = _revolute_tables(X_RF, X_CM, np.asarray(joint.revolute_axis()))
        mass, h, inertia = _group_inertia(tree, joint.child_body())
        parent = index_of.get(int(parent_root.index()), -1)
        assert parent < len(tables), "Drake numbers velocities from the root outwards"
        tables.append(JointTable(
            parent=parent, rotation=rotation, position=position,
            motion=motion, mass=mass, first_moment=h, inertia=inertia,
            damping=float(joint.default_damping()),
            reflected_inertia=float(reflected.get(int(joint.index()), 0.0))))
    return ArmTables(joints=tuple(tables),
                     gravity=np.asarray(plant.gravity_field().gravity_vector(), dtype=float))


# --- arithmetic on scalars (floats, arrays or traced nodes) -------------------


def _const(x) -> bool:
    return isinstance(x, (int, float))


def mul(a, b):
    """a·b, skipping an exact 0 or ±1 factor."""
    for x, y in ((a, b), (b, a)):
        if _const(x):
            if x == 0:
                return 0.0
            if x == 1:
                return y
            if x == -1:
                return -y
    return a * b


def add(a, b):
    """a + b, skipping an exact 0."""
    if _const(a) and a == 0:
        return b
    if _const(b) and b == 0:
        return a
    return a + b


def sub(a, b):
    """a − b, skipping an exact 0."""
    if _const(b) and b == 0:
        return a
    if _const(a) and a == 0:
        return -b
    return a - b


def _sum(terms):
    total = 0.0
    for term in terms:
        total = add(total, term)
    return total


def dot(u, w):
    return _sum(mul(a, b) for a, b in zip(u, w))


def vadd(u, w):
    return [add(a, b) for a, b in zip(u, w)]


def vscale(k, u):
    return [mul(k, a) for a in u]


def cross(u, w):
    return [sub(mul(u[1], w[2]), mul(u[2], w[1])), sub(mul(u[2], w[0]), mul(u[0], w[2])),
            sub(mul(u[0], w[1]), mul(u[1], w[0]))]


def matvec(R, u):
    return [dot(row, u) for row in R]


def tmatvec(R, u):
    """Rᵀ u."""
    return [dot([R[0][c], R[1][c], R[2][c]], u) for c in range(3)]


# --- the recursive algorithms -------------------------------------------------


def kinematics(tables: ArmTables, cos_q, sin_q):
    """Per joint (R, p): the child's rotation into its parent's frame (3×3
    nested lists) and its origin there, from cos q and sin q (n each)."""
    poses = []
    for j, c, s in zip(tables.joints, cos_q, sin_q):
        R0, Rc, Rs = (x.tolist() for x in j.rotation)
        R = [[add(add(R0[r][k], mul(c, Rc[r][k])), mul(s, Rs[r][k])) for k in range(3)]
             for r in range(3)]
        p0, pc, ps = (x.tolist() for x in j.position)
        p = [add(add(p0[k], mul(c, pc[k])), mul(s, ps[k])) for k in range(3)]
        poses.append((R, p))
    return poses


def _to_child(R, p, w, u):
    """A motion vector (w, u) of the parent, in the child's coordinates."""
    return tmatvec(R, w), tmatvec(R, vadd(u, cross(w, p)))


def _to_parent(R, p, n, f):
    """A force (n, f) on the child, in the parent's coordinates."""
    f_p = matvec(R, f)
    return vadd(matvec(R, n), cross(p, f_p)), f_p


def _inertia_times(j: JointTable, w, u):
    """The spatial inertia of joint j's group times a motion vector (w, u)."""
    h = j.first_moment.tolist()
    return (vadd(matvec(j.inertia.tolist(), w), cross(h, u)),
            [sub(mul(j.mass, a), b) for a, b in zip(u, cross(h, w))])


def inverse_dynamics(tables: ArmTables, poses, v, vdot, *, gravity: bool = True):
    """The rigid-body torques M(q) q̇' + C(q, q̇) q̇ − τ_g(q) (1) at poses
    (`kinematics`), velocities v and accelerations vdot (n each), by the
    recursive Newton-Euler algorithm (without gravity: no τ_g)."""
    g = tables.gravity.tolist() if gravity else [0.0, 0.0, 0.0]
    zero = [0.0, 0.0, 0.0]
    motion, forces = [], []
    for j, (R, p), qd, qdd in zip(tables.joints, poses, v, vdot):
        sa, sl = (vscale(qd, x) for x in (j.motion[:3].tolist(), j.motion[3:].tolist()))
        if j.parent < 0:
            wp, up, ap, bp = zero, zero, zero, [-x for x in g]     # the world moves at −g
        else:
            wp, up, ap, bp = motion[j.parent]
        w, u = _to_child(R, p, wp, up)
        w, u = vadd(w, sa), vadd(u, sl)
        alpha, acc = _to_child(R, p, ap, bp)
        alpha = vadd(vadd(alpha, vscale(qdd, j.motion[:3].tolist())), cross(w, sa))
        acc = vadd(vadd(acc, vscale(qdd, j.motion[3:].tolist())), vadd(cross(w, sl), cross(u, sa)))
        motion.append((w, u, alpha, acc))
        n_a, f_a = _inertia_times(j, alpha, acc)
        n_v, f_v = _inertia_times(j, w, u)
        forces.append([vadd(n_a, vadd(cross(w, n_v), cross(u, f_v))), vadd(f_a, cross(w, f_v))])
    tau = [0.0] * tables.n
    for k in reversed(range(tables.n)):
        j, (n, f) = tables.joints[k], forces[k]
        tau[k] = dot(j.motion.tolist(), [*n, *f])
        if j.parent >= 0:
            R, p = poses[k]
            n_p, f_p = _to_parent(R, p, n, f)
            forces[j.parent] = [vadd(forces[j.parent][0], n_p), vadd(forces[j.parent][1], f_p)]
    return tau


def _composite_to_parent(R, p, body):
    """(m, h, Io) of a composite body in its parent's coordinates."""
    m, h, Io = body
    w = matvec(R, h)
    RI = [matvec(Io, [R[r][0], R[r][1], R[r][2]]) for r in range(3)]     # rows of R Io
    rot = [[dot(RI[r], [R[c][0], R[c][1], R[c][2]]) for c in range(3)] for r in range(3)]
    # Io' = R Io Rᵀ + m (|p|² I − p pᵀ) + 2 (p·w) I − w pᵀ − p wᵀ
    diag = add(mul(m, dot(p, p)), mul(2.0, dot(p, w)))
    shifted = [[sub(sub(rot[r][c], mul(m, mul(p[r], p[c]))), add(mul(w[r], p[c]), mul(p[r], w[c])))
                for c in range(3)] for r in range(3)]
    for r in range(3):
        shifted[r][r] = add(shifted[r][r], diag)
    return m, vadd(w, vscale(m, p)), shifted


def mass_matrix(tables: ArmTables, poses):
    """M_rb(q) (n×n nested lists, bodies only) at poses (`kinematics`), by
    the composite-rigid-body algorithm."""
    n = tables.n
    composite = [(j.mass, j.first_moment.tolist(), j.inertia.tolist()) for j in tables.joints]
    for k in reversed(range(n)):
        parent = tables.joints[k].parent
        if parent >= 0:
            m, h, Io = _composite_to_parent(*poses[k], composite[k])
            pm, ph, pI = composite[parent]
            composite[parent] = (m + pm, vadd(h, ph), [vadd(a, b) for a, b in zip(Io, pI)])
    M = [[0.0] * n for _ in range(n)]
    for k, j in enumerate(tables.joints):
        m, h, Io = composite[k]
        sa, sl = j.motion[:3].tolist(), j.motion[3:].tolist()
        n_f = vadd(matvec(Io, sa), cross(h, sl))
        f_f = [sub(mul(m, a), b) for a, b in zip(sl, cross(h, sa))]
        M[k][k] = dot(j.motion.tolist(), [*n_f, *f_f])
        row, where = k, j
        while where.parent >= 0:
            n_f, f_f = _to_parent(*poses[row], n_f, f_f)
            row, where = where.parent, tables.joints[where.parent]
            M[k][row] = M[row][k] = dot(where.motion.tolist(), [*n_f, *f_f])
    return M


def arm_terms(tables: ArmTables, cos_q, sin_q, v, vdot, scale) -> tuple[list, list, list]:
    """(τ, r, M1) of (1) and (7) at the controller model's mass scale
    `scale`, from one pass of the recursions (module docstring):

        τ  = M(q, s) q̇' + b(q, q̇, s) = s τ_rb + ρ q̇' + D q̇       (7), n
        r  = τ − (M(q, 1) q̇' + b(q, q̇, 1)) = (s − 1) τ_rb          n
        M1 = M(q, 1) = M_rb(q) + diag(ρ)                            n×n nested lists

    with τ_rb = M_rb(q) q̇' + C(q, q̇) q̇ − τ_g(q) the rigid-body inverse
    dynamics at q̇' = `vdot` (one Newton-Euler pass), so that the arm driven
    by τ + τ_ext moves as q̈ = q̇' + M1⁻¹ (r + τ_ext) (1): no product of a
    mass matrix with a vector, and no second set of terms for the arm."""
    poses = kinematics(tables, cos_q, sin_q)
    rigid = inverse_dynamics(tables, poses, v, vdot)
    tau = [add(add(mul(scale, t), mul(j.reflected_inertia, a)), mul(j.damping, w))
           for t, j, a, w in zip(rigid, tables.joints, vdot, v)]
    error = sub(scale, 1.0)
    M1 = mass_matrix(tables, poses)
    for k, j in enumerate(tables.joints):
        M1[k][k] = add(M1[k][k], j.reflected_inertia)
    return tau, [mul(error, t) for t in rigid], M1


def torques(tables: ArmTables, q, v, vdot):
    """τ = M(q) q̈ + C(q, q̇) q̇ − τ_g(q) + D q̇ (1), (7) of the unscaled arm,
    with ρ q̈ of the actuators, at q, v, vdot (n each, floats or arrays)."""
    poses = kinematics(tables, [np.cos(x) for x in q], [np.sin(x) for x in q])
    tau = inverse_dynamics(tables, poses, v, vdot)
    return [add(add(t, mul(j.reflected_inertia, a)), mul(j.damping, w))
            for t, j, a, w in zip(tau, tables.joints, vdot, v)]
