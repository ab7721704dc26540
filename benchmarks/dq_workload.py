"""The paper's workload in DQ Robotics (its Sec. VI-D: Python + DQ Robotics + quadprog).

The 9-DOF chain (5 torso + 4 left-arm joints) of the same Poppy model is converted to a
standard-DH ``DQ_SerialManipulatorDH``: the joint axes are read from Drake's plant at q = 0 and
the DH frames are found by the usual common-normal construction (any serial chain of revolute
axes has such a parameterisation; the DH frames are not Drake's frames, so every Drake frame the
workload needs is attached to its DH link by a constant dual quaternion computed at q = 0).
:func:`verify_kinematics` checks every such frame's pose against Drake's to 1e-9 at random q.

One control step (:meth:`DqWorkload.step`, velocity level, eq. 1) then builds the task and the
15 VFI rows from ``DQ_Kinematics``' static distance Jacobians and solves with
``quadprog.solve_qp``:

* task: cup base to table, ``point_to_plane_distance_jacobian``;
* cone: ``line_to_line_angle_jacobian`` (cup axis vs the world vertical, static);
* 4 lateral planes: ``point_to_plane_distance_jacobian`` (world planes, static);
* 9 joint limits: line-to-line angle with the reference fixed in the joint's *parent* frame —
  moving vs moving. DQ's Jacobians assume a static workspace primitive, so the row's Jacobian is
  the sum of two of them, each primitive in turn playing the robot's part with the other frozen
  (exact for a distance that depends on both, by the chain rule);
* torso–arm: ``line_to_line_distance_jacobian`` (forearm vs torso line), with the point–line
  fallback (``point_to_line_distance_jacobian`` for hand/elbow + ``line_to_point_distance_jacobian``
  for the moving torso line) chosen by the same rule as ``TorsoArmConstraint.select``; the torso
  line moves with the first 5 joints, so again the sum of the two static Jacobians.

Two variants (``DqWorkload(controller, variant=...)``):

* ``"paper"`` — what the paper's Sec. VI-D did and the fair anchor of issue 16: one static
  ``DQ_Kinematics`` Jacobian per row, the robot-side primitive moving and the other one frozen
  (joint limits: the child line only; torso–arm: the forearm or hand/elbow only). Its command
  differs from ours (and from ``"exact"``) where the frozen primitive moves.
* ``"exact"`` — the sum of the two static Jacobians of every moving-vs-moving pair (above):
  twice the Jacobians of those rows, the same command as ours.

Both do the torso–arm selection in plain floats (what an efficient DQ script would do; numpy's
``cross`` on 3-vectors costs ~15 µs a call).

Only the velocity level is implemented: DQ Robotics has no dynamics (M, n of eq. 4) and no
second-order distance Jacobian derivatives for all of these pairs, so a torque-level DQ step
would be mostly our own code; the torque comparison is reported as not available.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dqrobotics import DQ, E_, conj, haminus8, translation, vec4  # noqa: E402
from dqrobotics.robot_modeling import DQ_Kinematics, DQ_SerialManipulatorDH  # noqa: E402
import quadprog  # noqa: E402

from vfi_drake.constraints.cone import ConeConstraint  # noqa: E402
from vfi_drake.constraints.joint_limits import JointLimitsConstraint  # noqa: E402
from vfi_drake.constraints.plane import PlaneConstraint  # noqa: E402
from vfi_drake.constraints.torso_arm import TorsoArmConstraint  # noqa: E402
from vfi_drake.core.geometry import PARALLEL_EPS  # noqa: E402


def _dq_from_matrix(X: np.ndarray) -> DQ:
    """Unit dual quaternion of a 4×4 (or 3×4) homogeneous transform."""
    R, p = X[:3, :3], X[:3, 3]
    from pydrake.math import RotationMatrix
    qt = RotationMatrix(R).ToQuaternion()
    r = DQ([qt.w(), qt.x(), qt.y(), qt.z()])
    return r + 0.5 * E_ * DQ([0.0, *p]) * r


def _matrix_from_dq(x: DQ) -> np.ndarray:
    r = x.P()
    w, a, b, c = vec4(r)
    R = np.array([[1 - 2 * (b * b + c * c), 2 * (a * b - c * w), 2 * (a * c + b * w)],
                  [2 * (a * b + c * w), 1 - 2 * (a * a + c * c), 2 * (b * c - a * w)],
                  [2 * (a * c - b * w), 2 * (b * c + a * w), 1 - 2 * (a * a + b * b)]])
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = vec4(translation(x))[1:]
    return X


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def dh_from_axes(points: np.ndarray, axes: np.ndarray):
    """Standard DH parameters (θ offsets, d, a, α) and the base pose (4×4) of a revolute chain
    whose joint i has the world line ``(points[i], axes[i])`` at q = 0."""
    n = len(axes)
    z = [a / np.linalg.norm(a) for a in axes]
    # Frame 0: z0 on axis 1.
    z0 = z[0]
    x0 = np.cross(z0, [0.0, 0.0, 1.0] if abs(z0[2]) < 0.9 else [1.0, 0.0, 0.0])
    x0 /= np.linalg.norm(x0)
    o0 = points[0].astype(float)
    B = np.eye(4)
    B[:3, 0], B[:3, 1], B[:3, 2], B[:3, 3] = x0, np.cross(z0, x0), z0, o0
    frames = [(o0, x0, z0)]
    th, ds, as_, al = [], [], [], []
    for i in range(n):
        o_prev, x_prev, z_prev = frames[-1]
        if i + 1 < n:
            zi, pi = z[i + 1], points[i + 1].astype(float)
        else:  # last frame: on the last axis, same orientation as its predecessor after θ
            zi, pi = z_prev, o_prev
        c = np.cross(z_prev, zi)
        if np.linalg.norm(c) > 1e-9:
            # Closest points of the lines (o_prev + s z_prev) and (pi + t zi).
            w = o_prev - pi
            b = z_prev @ zi
            dd, e = z_prev @ w, zi @ w
            den = 1.0 - b * b
            s = (b * e - dd) / den
            t = (e - b * dd) / den
            foot, oi = o_prev + s * z_prev, pi + t * zi
            xi = c / np.linalg.norm(c)
        else:
            foot = o_prev
            oi = pi + ((o_prev - pi) @ zi) * zi
            r = oi - foot
            xi = r / np.linalg.norm(r) if np.linalg.norm(r) > 1e-9 else x_prev
        d = (foot - o_prev) @ z_prev
        theta = np.arctan2(np.cross(x_prev, xi) @ z_prev, x_prev @ xi)
        a = (oi - foot) @ xi
        alpha = np.arctan2(np.cross(z_prev, zi) @ xi, z_prev @ zi)
        th.append(theta), ds.append(d), as_.append(a), al.append(alpha)
        frames.append((oi, xi, zi))
    return np.array([th, ds, as_, al]), B


class DqWorkload:
    """The cup-on-table velocity workload (task + 15 rows + quadprog) in DQ Robotics, built from
    the controller's plant and constraints so that both sides see the same geometry and gains."""

    def __init__(self, controller, variant: str = "paper") -> None:
        if variant not in ("paper", "exact"):
            raise ValueError(f"variant must be 'paper' or 'exact', got {variant!r}")
        self.exact = variant == "exact"
        plant = controller.plant
        self.plant, self.ctx = plant, plant.CreateDefaultContext()
        self.cols = controller._cols
        self.joints = [plant.GetJointByName(n) for n in controller.controlled_joints]
        n = self.n = len(self.joints)
        plant.SetPositions(self.ctx, np.zeros(plant.num_positions()))
        W = plant.world_frame()
        pts, axes = [], []
        for jt in self.joints:
            X = plant.CalcRelativeTransform(self.ctx, W, jt.frame_on_child()).GetAsMatrix4()
            pts.append(X[:3, 3])
            axes.append(X[:3, :3] @ np.asarray(jt.revolute_axis()))
        dh, B = dh_from_axes(np.array(pts), np.array(axes))
        self.robot = DQ_SerialManipulatorDH(np.vstack([dh, np.zeros(n)]))  # type 0 = revolute
        self.robot.set_reference_frame(_dq_from_matrix(B))
        self.robot.set_base_frame(_dq_from_matrix(B))
        # Body -> DH link index: a body moves with the chain's joints up to the last one among
        # its ancestors (-1: world-fixed).
        child_link = {int(jt.child_body().index()): i for i, jt in enumerate(self.joints)}

        def link_of(body) -> int:
            while int(body.index()) not in child_link:
                if body.index() == plant.world_body().index():
                    return -1
                body = plant.GetJointByName(_parent_joint_name(plant, body)).parent_body()
            return child_link[int(body.index())]

        self._link_of = link_of
        q0 = np.zeros(n)
        self.fkm0 = [self.robot.fkm(q0, i) for i in range(n)]

        def attach(frame, p_F=np.zeros(3)):
            X = plant.CalcRelativeTransform(self.ctx, W, frame).GetAsMatrix4()
            X[:3, 3] += X[:3, :3] @ p_F
            link = link_of(frame.body())
            x = _dq_from_matrix(X)
            return (link, x if link < 0 else conj(self.fkm0[link]) * x)

        cons = {c.name: c for c in controller.constraints}
        task_pt = controller._task.pairs()[0][1]
        self.task_plane = controller._task.pairs()[0][2]
        self.x_d = float(controller._task.x_d[0])
        self.cup_base = attach(task_pt.frame, task_pt.p_F)
        cone: ConeConstraint = cons["cup_cone"]
        line, ref = cone.pairs()[0][1], cone.pairs()[0][2]
        self.cup = attach(line.frame, line.p_F)
        self.cup_dir = DQ([0.0, *line.direction_F])
        self.cone_ref = self._world_line(ref)
        self.cone_safe = float(cone.row_spec().D_safe[0])
        self.planes = []
        for name in ("lateral_1", "lateral_2", "lateral_3", "lateral_4"):
            pc: PlaneConstraint = cons[name]
            pt, pl = pc.pairs()[0][1], pc.pairs()[0][2]
            assert pt.frame.index() == task_pt.frame.index() and np.allclose(pt.p_F, task_pt.p_F)
            self.planes.append((self._world_plane(pl), pc.config.d_safe))
        self.plane_of_task = self._world_plane(self.task_plane)
        jl: JointLimitsConstraint = cons["joint_limits"]
        self.limits = []
        for (kind, child, parent), f_safe in zip(jl.pairs(), jl.row_spec().D_safe):
            self.limits.append((attach(child.frame, child.p_F), DQ([0.0, *child.direction_F]),
                                attach(parent.frame, parent.p_F), DQ([0.0, *parent.direction_F]), float(f_safe)))
        ta: TorsoArmConstraint = cons["torso_arm"]
        (_, forearm, torso), (_, hand, _), (_, elbow, _) = ta.pairs()
        self.torso = (attach(torso.frame, torso.p_F), DQ([0.0, *torso.direction_F]))
        self.forearm = (attach(forearm.frame, forearm.p_F), DQ([0.0, *forearm.direction_F]))
        self.hand = attach(hand.frame, hand.p_F)
        self.elbow = attach(elbow.frame, elbow.p_F)
        self.d_safe2 = ta.d_safe**2
        cfg = controller.config
        self.eta, self.lam, self.eta_vfi = cfg.eta, cfg.damping, cfg.vfi.eta
        self.mode = 0

    def _world_line(self, line) -> DQ:
        X = self.plant.CalcRelativeTransform(self.ctx, self.plant.world_frame(), line.frame).GetAsMatrix4()
        assert line.frame.body().index() == self.plant.world_body().index()
        l = X[:3, :3] @ line.direction_F
        p = X[:3, :3] @ line.p_F + X[:3, 3]
        return DQ([0.0, *l]) + E_ * DQ([0.0, *np.cross(p, l)])

    def _world_plane(self, plane) -> DQ:
        X = self.plant.CalcRelativeTransform(self.ctx, self.plant.world_frame(), plane.frame).GetAsMatrix4()
        assert plane.frame.body().index() == self.plant.world_body().index()
        nrm = X[:3, :3] @ plane.normal_F
        p = X[:3, :3] @ plane.p_F + X[:3, 3]
        return DQ([0.0, *nrm]) + E_ * float(nrm @ p)

    # ------------------------------------------------------------------ kinematics

    def _pose(self, att, fk, Jk, jacobian: bool = True):
        """Pose (DQ) and 8×n pose Jacobian (``None`` unless ``jacobian``) of an attached frame."""
        link, C = att
        if not jacobian:
            return (C if link < 0 else fk[link] * C), None
        if link < 0:
            return C, np.zeros((8, self.n))
        J = np.zeros((8, self.n))
        J[:, :link + 1] = haminus8(C) @ Jk[link]
        return fk[link] * C, J

    def kinematics(self, q9: np.ndarray):
        fk = [self.robot.fkm(q9, i) for i in range(self.n)]
        Jk = [self.robot.pose_jacobian(q9, i) for i in range(self.n)]
        return fk, Jk

    def verify_kinematics(self, trials: int = 5, seed: int = 0) -> float:
        """Largest |pose difference| (4×4 entries) of every attached frame vs Drake at random q."""
        rng = np.random.default_rng(seed)
        plant, ctx, W = self.plant, self.ctx, self.plant.world_frame()
        worst = 0.0
        frames = [(self.cup_base, None)]
        for jt in self.joints:
            frames += [(self._attach_check(jt.frame_on_child()), jt.frame_on_child()),
                       (self._attach_check(jt.frame_on_parent()), jt.frame_on_parent())]
        for _ in range(trials):
            q = np.zeros(plant.num_positions())
            q9 = rng.uniform(-1.0, 1.0, self.n)
            q[[jt.position_start() for jt in self.joints]] = q9
            plant.SetPositions(ctx, q)
            fk, Jk = self.kinematics(q9)
            for att, frame in frames[1:]:
                X_dq = _matrix_from_dq(self._pose(att, fk, Jk)[0])
                X_dr = plant.CalcRelativeTransform(ctx, W, frame).GetAsMatrix4()
                worst = max(worst, float(np.abs(X_dq - X_dr).max()))
        plant.SetPositions(ctx, np.zeros(plant.num_positions()))
        return worst

    def _attach_check(self, frame):
        plant, W = self.plant, self.plant.world_frame()
        ctx0 = plant.CreateDefaultContext()
        X = plant.CalcRelativeTransform(ctx0, W, frame).GetAsMatrix4()
        link = self._link_of(frame.body())
        x = _dq_from_matrix(X)
        return (link, x if link < 0 else conj(self.fkm0[link]) * x)

    # ------------------------------------------------------------------ one step

    def rows(self, q9: np.ndarray):
        """Task (x̃, J) and the 15 rows (A, b) at the chain configuration ``q9``."""
        K = DQ_Kinematics
        fk, Jk = self.kinematics(q9)
        eta = self.eta_vfi
        A, b = [], []
        # Cup base point (task + 4 lateral planes).
        x, Jx = self._pose(self.cup_base, fk, Jk)
        t = translation(x)
        Jt = K.translation_jacobian(Jx, x)
        J_task = K.point_to_plane_distance_jacobian(Jt, t, self.plane_of_task)
        x_err = float(vec4(t) @ vec4(self.plane_of_task.P())) - float(vec4(self.plane_of_task.D())[0]) - self.x_d
        # Cone: cup axis vs the world vertical, keep in.
        xc, Jc = self._pose(self.cup, fk, Jk)
        lc = _line(xc, self.cup_dir)
        Jl = K.line_jacobian(Jc, xc, self.cup_dir)
        Jang = K.line_to_line_angle_jacobian(Jl, lc, self.cone_ref)
        f = _angle_f(lc, self.cone_ref)
        A.append(Jang[0]), b.append(-eta * (f - self.cone_safe))
        # Lateral planes: keep out of the back side (D ≥ d_safe).
        for plane, d_safe in self.planes:
            Jp = K.point_to_plane_distance_jacobian(Jt, t, plane)
            D = float(vec4(t) @ vec4(plane.P())) - float(vec4(plane.D())[0])
            A.append(-Jp[0]), b.append(eta * (D - d_safe))
        # Joint limits: child line vs parent line (both moving), keep in.
        for child, u, parent, u_ref, f_safe in self.limits:
            xa, Ja = self._pose(child, fk, Jk)
            xb, Jb = self._pose(parent, fk, Jk, jacobian=self.exact)
            la, lb = _line(xa, u), _line(xb, u_ref)
            J = K.line_to_line_angle_jacobian(K.line_jacobian(Ja, xa, u), la, lb)
            if self.exact and parent[0] >= 0:
                J = J + K.line_to_line_angle_jacobian(K.line_jacobian(Jb, xb, u_ref), lb, la)
            A.append(J[0]), b.append(-eta * (_angle_f(la, lb) - f_safe))
        # Torso–arm (eq. 13): line–line or point–line fallback, keep out, both moving.
        (tatt, tdir), (fatt, fdir) = self.torso, self.forearm
        xt, Jtor = self._pose(tatt, fk, Jk, jacobian=self.exact)
        xf, Jfor = self._pose(fatt, fk, Jk)
        lt, lf = _line(xt, tdir), _line(xf, fdir)
        Jlt = K.line_jacobian(Jtor, xt, tdir) if self.exact else None
        xh, Jh = self._pose(self.hand, fk, Jk)
        xe, Je = self._pose(self.elbow, fk, Jk)
        mode, D = self._select(lt, lf, translation(xh), translation(xe))
        if mode == 0:
            Jlf = K.line_jacobian(Jfor, xf, fdir)
            J = K.line_to_line_distance_jacobian(Jlf, lf, lt)
            if self.exact:
                J = J + K.line_to_line_distance_jacobian(Jlt, lt, lf)
        else:
            xp, Jp = (xh, Jh) if mode == 1 else (xe, Je)
            tp = translation(xp)
            J = K.point_to_line_distance_jacobian(K.translation_jacobian(Jp, xp), tp, lt)
            if self.exact:
                J = J + K.line_to_point_distance_jacobian(Jlt, lt, tp)
        A.append(-J[0]), b.append(eta * (D - self.d_safe2))
        self.mode = mode
        return x_err, J_task[0], np.array(A), np.array(b)

    def _select(self, lt: DQ, lf: DQ, hand_t: DQ, elbow_t: DQ):
        """Same rule as TorsoArmConstraint.select, on DQ primitives, in plain floats; returns
        (mode, D)."""
        la, ma = vec4(lf.P())[1:].tolist(), vec4(lf.D())[1:].tolist()
        lb, mb = vec4(lt.P())[1:].tolist(), vec4(lt.D())[1:].tolist()
        oa = _cross3(la, ma)  # the line's point closest to the origin
        ob = _cross3(lb, mb)
        hand = vec4(hand_t)[1:].tolist()
        elbow = vec4(elbow_t)[1:].tolist()
        c = _cross3(la, lb)
        cc = _dot3(c, c)
        if cc >= PARALLEL_EPS**2:
            w = [oa[i] - ob[i] for i in range(3)]
            bb, delta, eps_ = _dot3(la, lb), _dot3(la, w), _dot3(lb, w)
            s_f = (bb * eps_ - delta) / (1.0 - bb * bb)
            s_h = _dot3(la, [hand[i] - oa[i] for i in range(3)])
            s_e = _dot3(la, [elbow[i] - oa[i] for i in range(3)])
            if min(s_h, s_e) <= s_f <= max(s_h, s_e):
                return 0, _dot3([ob[i] - oa[i] for i in range(3)], c) ** 2 / cc
        uh = _cross3([hand[i] - ob[i] for i in range(3)], lb)
        ue = _cross3([elbow[i] - ob[i] for i in range(3)], lb)
        dh, de = _dot3(uh, uh), _dot3(ue, ue)
        return (1, dh) if dh <= de else (2, de)

    def step(self, q9: np.ndarray) -> np.ndarray:
        """One velocity-level control step (eq. 1 with first-order VFIs), solved with quadprog."""
        x_err, J, A, b = self.rows(q9)
        n = self.n
        H = 2.0 * (np.outer(J, J) + self.lam**2 * np.eye(n))
        f = 2.0 * self.eta * J * x_err
        # quadprog: min ½xᵀGx − aᵀx s.t. Cᵀx ≥ b
        return quadprog.solve_qp(H, -f, -A.T, -b, 0)[0]


def _cross3(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot3(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _line(x: DQ, direction: DQ) -> DQ:
    """Plücker line through x's translation along x's rotation applied to ``direction``."""
    r = x.P()
    l = r * direction * conj(r)
    return l + E_ * _cross_dq(translation(x), l)


def _cross_dq(a: DQ, b: DQ) -> DQ:
    return 0.5 * (a * b - b * a)


def _angle_f(la: DQ, lb: DQ) -> float:
    d = vec4(la.P()) - vec4(lb.P())
    return float(d @ d)


def _parent_joint_name(plant, body) -> str:
    for ji in plant.GetJointIndices():
        jt = plant.get_joint(ji)
        if jt.child_body().index() == body.index():
            return jt.name()
    raise ValueError(f"body {body.name()} has no parent joint")


def run_dq(steps: int, ours_states: dict | None = None, variants: tuple[str, ...] = ("paper", "exact")) -> dict:
    """Time DQ's step (each variant) on the states of our closed-loop velocity run
    (``ours_states['velocity']``: a list of (q, command, diagnostics)), or on a fresh run's
    states if not given; check the commands against ours on a few states. The variants are
    timed interleaved, state by state, so that both see the same machine load."""
    from step_latency import SCENARIOS, closed_loop_states  # noqa: PLC0415
    from _common import stats_us  # noqa: PLC0415

    out: dict = {}
    states, controller = (ours_states or {}).get("velocity") or closed_loop_states("velocity", "daqp", steps)
    work = {v: DqWorkload(controller, v) for v in variants}
    error = next(iter(work.values())).verify_kinematics()
    qi = np.array([jt.position_start() for jt in next(iter(work.values())).joints])
    times = {v: [] for v in variants}
    diffs = {v: [] for v in variants}
    for k, (q, cmd, _diag) in enumerate(states):
        q9 = q[qi]
        for v, dq in work.items():
            t0 = time.perf_counter()
            u = dq.step(q9)
            times[v].append(time.perf_counter() - t0)
            if k % max(1, len(states) // 20) == 0:
                diffs[v].append(float(np.abs(u - cmd[controller._cols]).max()))
    notes = {"paper": "DQ_SerialManipulatorDH + DQ_Kinematics (one static Jacobian a row, as the paper) + quadprog",
             "exact": "DQ_SerialManipulatorDH + DQ_Kinematics (both static Jacobians of moving pairs) + quadprog"}
    for v in variants:
        out[f"velocity_{v}"] = {"pose_error_vs_drake": error, "step_us": stats_us(times[v][1:]),
                                "max_command_difference": max(diffs[v]), "compared_states": len(diffs[v]),
                                "scenario": SCENARIOS["velocity"], "note": notes[v]}
    out["torque"] = {"note": "not implemented: DQ Robotics has no dynamics (M, n) nor second-order Jacobians for these pairs"}
    return out


__all__ = ["DqWorkload", "dh_from_axes", "run_dq"]
