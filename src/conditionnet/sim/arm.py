"""The Franka Panda: its model, IK, joint and Cartesian commands, and the joint sweep of a control tick.

The arm is position-controlled kinematically: each tick the commanded end-effector pose is solved by IK
(null-space lists over all 9 movable joints, so limits and rest postures are honoured) and the joints
are set along a straight line in joint space across the physics substeps. Its motors are off, so
contacts push objects but never deflect the arm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .geometry import slerp

ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
EE_LINK = 11  # panda_grasptarget, between the fingertips
MOVABLE = ARM_JOINTS + FINGER_JOINTS
FINGER_OPEN = 0.04
HOME_Q = (0.0, -0.55, 0.0, -2.3, 0.0, 1.85, 0.785)
# Rest posture for side grasps and pouring: elbow up, wrist pointing forward (IK from HOME falls into
# a wrist-flipped posture for a horizontal approach).
SIDE_Q = (-0.43, 0.59, -0.19, -2.48, 2.56, 1.58, 0.915)

# link index -> colour for the low-poly robot (white shells, dark joints and fingers, like a Panda)
PANDA_LINK_COLOURS = {
    -1: (0.92, 0.92, 0.92),
    0: (0.95, 0.95, 0.95),
    1: (0.95, 0.95, 0.95),
    2: (0.93, 0.93, 0.93),
    3: (0.95, 0.95, 0.95),
    4: (0.93, 0.93, 0.93),
    5: (0.35, 0.35, 0.38),
    6: (0.25, 0.25, 0.28),
    8: (0.9, 0.9, 0.9),
    9: (0.2, 0.2, 0.22),
    10: (0.2, 0.2, 0.22),
}


class PandaUrdf:
    """The Panda URDF; with robot_visual="collision" a copy drawing its low-poly collision meshes.

    The visual meshes have ~100k triangles, which makes TinyRenderer ~3x slower than the 3.4k of the
    collision meshes; at 224x224 the difference is hardly visible. The copy is written once per scene.
    """

    def __init__(self, robot_visual: str):
        self.robot_visual = robot_visual
        self._tmpdir = None
        self._lowpoly: str | None = None

    def path(self) -> str:
        import pybullet_data

        if self.robot_visual == "full":
            return "franka_panda/panda.urdf"
        if self._lowpoly is None:
            self._lowpoly = self._write_lowpoly(Path(pybullet_data.getDataPath()) / "franka_panda")
        return self._lowpoly

    def _write_lowpoly(self, root: Path) -> str:
        import tempfile

        text = (root / "panda.urdf").read_text()
        text = text.replace("package://meshes/visual/", f"{root}/meshes/collision/")
        text = text.replace("package://meshes/", f"{root}/meshes/")
        self._tmpdir = tempfile.TemporaryDirectory(prefix="conditionnet-sim-")
        path = Path(self._tmpdir.name) / "panda_lowpoly.urdf"
        path.write_text(text)
        return str(path)

    def cleanup(self) -> None:
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None
            self._lowpoly = None


class PandaArm:
    """One loaded Panda: its posture, the commanded target, IK, and the joint sweep of each tick.

    The posture lives here (`joints()`, `finger`); PyBullet's joints are set to it by reset, and IK
    or forward kinematics that move them to probe a posture always put them back.
    """

    def __init__(self, p, client: int, robot: int, recolour: bool):
        self.p, self.client, self.robot = p, client, robot
        if recolour:
            for link, rgb in PANDA_LINK_COLOURS.items():
                p.changeVisualShape(robot, link, rgbaColor=list(rgb) + [1], physicsClientId=client)
        self._joint_limits()
        self._hold(np.zeros(len(ARM_JOINTS)), 0.0)  # the posture loadURDF leaves
        self._sweep = (self._q, self._finger, self._q, self._finger)

    def _joint_limits(self) -> None:
        lo, hi = [], []
        for j in MOVABLE:
            info = self.p.getJointInfo(self.robot, j, physicsClientId=self.client)
            lo.append(info[8])
            hi.append(info[9])
        self.lower = np.array(lo)
        self.upper = np.array(hi)
        self.ranges = self.upper - self.lower

    def motors_off(self) -> None:
        """The joints are driven kinematically, by reset each substep."""
        for j in MOVABLE:
            self.p.setJointMotorControl2(self.robot, j, self.p.VELOCITY_CONTROL, force=0, physicsClientId=self.client)

    def _hold(self, q_arm, finger: float) -> None:
        self._q = np.array(q_arm, dtype=float)
        self._finger = float(finger)
        self._q_goal = self._q.copy()
        self._finger_goal = self._finger
        self._ee_cmd = None
        self._joint_cmd = None

    def reset_to(self, q_arm, finger: float) -> None:
        """Put the arm in a posture with no command pending (set-up only)."""
        self._reset_joints(q_arm)
        for j in FINGER_JOINTS:
            self.p.resetJointState(self.robot, j, float(finger), physicsClientId=self.client)
        self._hold(q_arm, finger)

    # ------------------------------------------------------------------ posture and kinematics
    def joints(self) -> np.ndarray:
        return self._q.copy()

    @property
    def finger(self) -> float:
        """Per-finger opening now (m)."""
        return self._finger

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        ls = self.p.getLinkState(self.robot, EE_LINK, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(ls[4]), np.array(ls[5])

    def _reset_joints(self, q) -> None:
        for j, v in zip(ARM_JOINTS, q):
            self.p.resetJointState(self.robot, j, float(v), physicsClientId=self.client)

    def _ik(self, pos, quat, rest, iterations: int = 3) -> np.ndarray:
        """IK with null-space lists over all 9 movable joints; refined by re-solving from the answer."""
        saved = self._q.copy()
        rest_full = list(rest) + [self._finger, self._finger]
        q = saved
        for _ in range(iterations):
            sol = self.p.calculateInverseKinematics(
                self.robot,
                EE_LINK,
                list(pos),
                list(quat),
                lowerLimits=list(self.lower),
                upperLimits=list(self.upper),
                jointRanges=list(self.ranges),
                restPoses=rest_full,
                maxNumIterations=60,
                residualThreshold=1e-5,
                physicsClientId=self.client,
            )
            q = np.clip(np.array(sol[:7]), self.lower[:7], self.upper[:7])
            self._reset_joints(q)
            got, _ = self.ee_pose()
            if np.linalg.norm(got - np.asarray(pos)) < 2e-3:
                break
        self._reset_joints(saved)
        return q

    def solve_ik(self, pos, quat, rest, steps: int = 12) -> np.ndarray:
        """Joint angles reaching (pos, quat) in the posture family of `rest`; the arm is not moved.

        IK is walked along a straight line from the rest posture's own pose: one far jump lands
        PyBullet's damped-least-squares IK in a wrong local solution.
        """
        saved = self._q.copy()
        try:
            self._q = np.array(rest, dtype=float)
            self._reset_joints(self._q)
            p0, q0 = self.ee_pose()
            for k in range(1, steps + 1):
                a = k / steps
                self._q = self._ik(p0 + a * (np.asarray(pos) - p0), slerp(q0, quat, a), rest, iterations=4)
                self._reset_joints(self._q)
            return self._q.copy()
        finally:
            self._q = saved
            self._reset_joints(saved)

    def forward_kinematics(self, q) -> tuple[np.ndarray, np.ndarray]:
        saved = self._q.copy()
        self._reset_joints(q)
        try:
            return self.ee_pose()
        finally:
            self._reset_joints(saved)

    # ------------------------------------------------------------------ commands
    def command_joints(self, q) -> None:
        """Set joint targets reached at the end of the next tick (joint-space motion)."""
        self._joint_cmd = np.asarray(q, dtype=float)
        self._ee_cmd = None

    def command(self, pos, quat, rest, finger: float | None = None) -> None:
        """Set the end-effector target reached at the end of the next tick (and held after)."""
        self._ee_cmd = (np.asarray(pos, float), np.asarray(quat, float), tuple(rest))
        self._joint_cmd = None
        if finger is not None:
            self._finger_goal = float(finger)

    def set_gripper(self, finger: float) -> None:
        self._finger_goal = float(np.clip(finger, 0.0, FINGER_OPEN))

    def close_on(self, finger: float) -> None:
        """The fingers stop at `finger` now: they have closed on an object that wide."""
        self._finger = self._finger_goal = float(finger)
        for j in FINGER_JOINTS:
            self.p.resetJointState(self.robot, j, self._finger, physicsClientId=self.client)

    def commanded_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The end-effector pose the arm is heading for: the command, else where the hand is."""
        if self._ee_cmd is not None:
            return self._ee_cmd[0].copy(), self._ee_cmd[1].copy()
        if self._joint_cmd is not None:
            return self.forward_kinematics(self._joint_cmd)
        return self.ee_pose()

    def jump_to(self, pos, quat, rest) -> None:
        """Set-up only (not an executed motion): put the arm at a pose and command it to stay there."""
        self._q = self.solve_ik(pos, quat, rest)
        self._reset_joints(self._q)
        self._q_goal = self._q.copy()
        self._ee_cmd = (np.asarray(pos, float), np.asarray(quat, float), tuple(rest))
        self._joint_cmd = None

    # ------------------------------------------------------------------ one control tick
    def aim(self, push: np.ndarray | None) -> None:
        """Fix this tick's joint goal: the command, with the hand displaced by `push` (m) while pushed."""
        if self._ee_cmd is not None:
            pos, quat, rest = self._ee_cmd
            self._q_goal = self._ik(pos + (np.zeros(3) if push is None else push), quat, rest)
        elif self._joint_cmd is not None:
            self._q_goal = self._joint_cmd.copy()
            if push is not None:
                pos, quat = self.forward_kinematics(self._joint_cmd)
                self._q_goal = self._ik(pos + push, quat, tuple(self._joint_cmd))
        self._sweep = (self._q.copy(), self._finger, self._q_goal.copy(), self._finger_goal)

    def sweep(self, fraction: float) -> None:
        """Set the joints `fraction` (0..1] of the way from this tick's start to its goal."""
        q0, f0, q1, f1 = self._sweep
        q = q0 + fraction * (q1 - q0)
        f = f0 + fraction * (f1 - f0)
        self._reset_joints(q)
        for j in FINGER_JOINTS:
            self.p.resetJointState(self.robot, j, float(f), physicsClientId=self.client)

    def arrive(self) -> None:
        """The tick is over: the goal is the posture now."""
        _, _, self._q, self._finger = self._sweep
