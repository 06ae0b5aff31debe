"""The bartending world: a Franka Panda on a table with a bottle of juice, a cup, a cloth and dirt.

One `BartendingScene` owns one PyBullet `DIRECT` client (headless; several scenes may coexist in one
process). Time advances in control ticks of 1/fps seconds; each tick runs `substeps` physics steps.

Modelling choices (documented in docs/simulation.md):
- The arm is position-controlled kinematically: each tick the commanded end-effector pose is solved by IK
  (null-space lists over all 9 movable joints, so limits and rest postures are honoured) and the joints
  are interpolated across the substeps. A held object is carried rigidly with the hand (an ideal grasp
  constraint), so nothing swings; releasing it hands it back to the physics with the hand's velocity.
- External pushes on the arm follow a Cartesian impedance model: a force F displaces the hand by F/K.
- Juice is a count inside the bottle; when the bottle is tilted past a fill-dependent angle, particles
  (small dynamic spheres) leave the mouth and fall where physics takes them: into the cup or onto the
  table. Settled particles are put to sleep so they cost the solver nothing.
- Dirt is visual-only stains; a cloth pressed on the table removes stains (and spilled juice) under it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import assets
from .assets import BOTTLE, CLOTH, CUP, TABLE_TOP_Z
from .config import Randomization, Scenario, SceneConfig
from .geometry import compose, quat_from_axis_angle, relative, rotate, tilt_angle
from .quiet import suppress_c_output, suppress_c_stdout

ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
EE_LINK = 11  # panda_grasptarget, between the fingertips
MOVABLE = ARM_JOINTS + FINGER_JOINTS
FINGER_OPEN = 0.04
HOME_Q = (0.0, -0.55, 0.0, -2.3, 0.0, 1.85, 0.785)
# Rest posture for side grasps and pouring: elbow up, wrist pointing forward (IK from HOME falls into
# a wrist-flipped posture for a horizontal approach).
SIDE_Q = (-0.43, 0.59, -0.19, -2.48, 2.56, 1.58, 0.915)
GRAVITY = -9.81
PUSH_STIFFNESS = 500.0  # N/m: the impedance under which a person's push displaces the hand

# Nominal layout on the table (world frame; the robot base stands at the origin on the table top).
BOTTLE_HOME = (0.50, -0.22)
CUP_HOME = (0.53, 0.03)
CLOTH_HOME = (0.36, 0.30)
WIPE_CENTRE = (0.63, 0.26)
WIPE_HALF = (0.055, 0.045)

PALETTE = {
    "bottle": (0.15, 0.55, 0.25),
    "cup": (0.93, 0.93, 0.96),
    "cloth": (0.15, 0.3, 0.85),
    "table": (0.95, 0.93, 0.9),
    "juice": (1.0, 0.5, 0.0),
    "dirt": (0.3, 0.18, 0.07),
}


# link index -> colour for the low-poly robot (white shells, dark joints and fingers, like a Panda)
PANDA_LINK_COLOURS = {
    -1: (0.92, 0.92, 0.92), 0: (0.95, 0.95, 0.95), 1: (0.95, 0.95, 0.95), 2: (0.93, 0.93, 0.93),
    3: (0.95, 0.95, 0.95), 4: (0.93, 0.93, 0.93), 5: (0.35, 0.35, 0.38), 6: (0.25, 0.25, 0.28),
    8: (0.9, 0.9, 0.9), 9: (0.2, 0.2, 0.22), 10: (0.2, 0.2, 0.22),
}


@dataclass
class Push:
    force: np.ndarray
    ticks_left: int


@dataclass
class DirtPatch:
    body: int
    xy: tuple[float, float]
    radius: float


@dataclass
class CameraPose:
    eye: tuple[float, float, float]
    target: tuple[float, float, float]


DEFAULT_CAMERAS = {
    "front": CameraPose(eye=(1.22, 0.04, 1.2), target=(0.44, 0.02, 0.77)),
    "side": CameraPose(eye=(0.75, 0.8, 1.25), target=(0.47, -0.02, 0.7)),
}


@dataclass
class SceneState:
    """Python-side world state that PyBullet does not hold (all of it is per-scene, none global)."""

    tick: int = 0
    held: str | None = None
    held_rel: tuple[np.ndarray, np.ndarray] | None = None
    ever_held: set[str] = field(default_factory=set)
    juice_left: int = 0
    flow_credit: float = 0.0
    particles: list[int] = field(default_factory=list)
    particle_still: dict[int, int] = field(default_factory=dict)
    asleep: set[int] = field(default_factory=set)
    dirt: list[DirtPatch] = field(default_factory=list)
    pushes: list[Push] = field(default_factory=list)
    grasp_offset: np.ndarray | None = None
    events: list[tuple[int, str]] = field(default_factory=list)


class BartendingScene:
    """A headless PyBullet bartending world. Use as a context manager or call `close()`."""

    def __init__(
        self,
        config: SceneConfig | None = None,
        seed: int = 0,
        scenario: Scenario | None = None,
        randomization: Randomization | None = None,
    ):
        with suppress_c_output(stderr=True):  # pybullet prints its build time on import
            import pybullet as p  # imported here so `conditionnet.sim` imports without pybullet

        self.p = p
        self.config = config or SceneConfig()
        self.randomization = randomization or Randomization()
        self.substeps = self.config.substeps
        self.dt = 1.0 / self.config.physics_hz
        with suppress_c_stdout():
            self.client = p.connect(p.DIRECT)
        self.renderer_name = "tiny"
        self._renderer = p.ER_TINY_RENDERER
        self._egl_plugin = None
        if self.config.renderer in ("egl", "auto"):
            self._try_egl()
        self.bodies: dict[str, int] = {}
        self._com = {}
        self._lowpoly_urdf: str | None = None
        self._tmpdir = None
        self.state = SceneState()
        self.reset(seed, scenario)

    # ------------------------------------------------------------------ lifecycle
    def _try_egl(self) -> None:
        p = self.p
        try:
            import pkgutil

            egl = pkgutil.get_loader("eglRenderer")
            if egl is None:
                raise RuntimeError("no eglRenderer module")
            with suppress_c_stdout():
                plugin = p.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=self.client)
            if plugin < 0:
                raise RuntimeError("plugin did not load")
            self._egl_plugin = plugin
            self._renderer = p.ER_BULLET_HARDWARE_OPENGL
            self.renderer_name = "egl"
        except Exception:
            if self.config.renderer == "egl":
                raise RuntimeError(
                    "SceneConfig.renderer='egl' but the EGL plugin could not be loaded; install "
                    "libegl1 libegl-mesa0 libgl1-mesa-dri or use renderer='tiny'"
                ) from None

    def close(self) -> None:
        if self.client is not None:
            try:
                self.p.disconnect(physicsClientId=self.client)
            except Exception:
                pass
            self.client = None
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None

    def __enter__(self) -> "BartendingScene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    def reset(self, seed: int = 0, scenario: Scenario | None = None) -> None:
        """Rebuild the world for a new episode: randomised from `seed`, starting in `scenario`."""
        p, c = self.p, self.client
        self.seed = int(seed)
        self.scenario = scenario or Scenario()
        self.rng = np.random.default_rng(self.seed)
        self.state = SceneState()
        self.bodies = {}
        self._com: dict[str, tuple[float, float, float]] = {}
        self._bands_shown = -1
        with suppress_c_stdout():
            p.resetSimulation(physicsClientId=c)
            p.setGravity(0, 0, GRAVITY, physicsClientId=c)
            p.setPhysicsEngineParameter(
                fixedTimeStep=self.dt,
                numSolverIterations=self.config.solver_iterations,
                numSubSteps=0,
                physicsClientId=c,
            )
            import pybullet_data

            p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
            self.table = p.loadURDF("table/table.urdf", assets.TABLE_POS, physicsClientId=c)
            self.robot = p.loadURDF(self._panda_urdf(), [0, 0, TABLE_TOP_Z], useFixedBase=True, physicsClientId=c)
        if self.config.robot_visual == "collision":
            for link, rgb in PANDA_LINK_COLOURS.items():
                p.changeVisualShape(self.robot, link, rgbaColor=list(rgb) + [1], physicsClientId=c)
        self._joint_limits()
        self._draw_randomisation()
        p.changeVisualShape(self.table, -1, rgbaColor=list(self.colours["table"]) + [1], physicsClientId=c)
        for j in MOVABLE:
            # Motors off: the joints are driven kinematically by reset each substep.
            p.setJointMotorControl2(self.robot, j, p.VELOCITY_CONTROL, force=0, physicsClientId=c)
        self._particle_shapes()
        self._build_stage(self.scenario)

    def _panda_urdf(self) -> str:
        """The Panda URDF; with robot_visual="collision" a copy drawing its low-poly collision meshes.

        The visual meshes have ~100k triangles, which makes TinyRenderer ~3x slower than the 3.4k
        of the collision meshes; at 224x224 the difference is hardly visible.
        """
        import pybullet_data

        if self.config.robot_visual == "full":
            return "franka_panda/panda.urdf"
        if self._lowpoly_urdf is None:
            import tempfile

            root = Path(pybullet_data.getDataPath()) / "franka_panda"
            text = (root / "panda.urdf").read_text()
            text = text.replace("package://meshes/visual/", f"{root}/meshes/collision/")
            text = text.replace("package://meshes/", f"{root}/meshes/")
            self._tmpdir = tempfile.TemporaryDirectory(prefix="conditionnet-sim-")
            path = Path(self._tmpdir.name) / "panda_lowpoly.urdf"
            path.write_text(text)
            self._lowpoly_urdf = str(path)
        return self._lowpoly_urdf

    def _joint_limits(self) -> None:
        p = self.p
        lo, hi = [], []
        for j in MOVABLE:
            info = p.getJointInfo(self.robot, j, physicsClientId=self.client)
            lo.append(info[8])
            hi.append(info[9])
        self.lower = np.array(lo)
        self.upper = np.array(hi)
        self.ranges = self.upper - self.lower

    def _draw_randomisation(self) -> None:
        """Every random draw of an episode happens here, in a fixed order, so seeds reproduce worlds."""
        r = self.randomization if self.config.randomize else Randomization(0, 0, 0, 0, 0, 0)
        rng = self.rng

        def jitter(xy, half):
            return (xy[0] + rng.uniform(-half, half), xy[1] + rng.uniform(-half, half))

        self.layout = {
            "bottle": (*jitter(BOTTLE_HOME, r.object_xy), rng.uniform(-r.object_yaw, r.object_yaw)),
            "cup": (*jitter(CUP_HOME, r.object_xy), rng.uniform(-r.object_yaw, r.object_yaw)),
            "cloth": (*jitter(CLOTH_HOME, r.object_xy), rng.uniform(-r.object_yaw, r.object_yaw) * 0.5),
            "bottle_place": (*jitter(BOTTLE_HOME, r.object_xy), 0.0),
            "cloth_place": (*jitter(CLOTH_HOME, r.object_xy), rng.uniform(-r.object_yaw, r.object_yaw) * 0.5),
            "wipe": (*jitter(WIPE_CENTRE, r.object_xy * 0.5), 0.0),
        }
        self.colours = {}
        for name, rgb in PALETTE.items():
            j = r.colour if name not in ("juice", "dirt") else r.colour * 0.4
            self.colours[name] = tuple(float(np.clip(v + rng.uniform(-j, j), 0, 1)) for v in rgb)
        self.colours.update({k: tuple(v) for k, v in self.scenario.colours.items()})
        # light: a direction within a cone around "from the front-left, above"
        base = np.array([0.6, -0.4, 1.0])
        base /= np.linalg.norm(base)
        cone = math.radians(r.light_cone_deg)
        axis = np.cross(base, rng.normal(size=3))
        axis /= np.linalg.norm(axis) + 1e-12
        self.light_direction = rotate(quat_from_axis_angle(axis, rng.uniform(0, cone)), base)
        self.cameras: dict[str, CameraPose] = {}
        for name in self.config.cameras:
            if name not in DEFAULT_CAMERAS:
                raise ValueError(f"unknown camera {name!r}; available: {', '.join(DEFAULT_CAMERAS)}")
            cam = DEFAULT_CAMERAS[name]
            eye = np.array(cam.eye) + rng.uniform(-r.camera_eye, r.camera_eye, 3)
            tgt = np.array(cam.target) + rng.uniform(-r.camera_target, r.camera_target, 3)
            self.cameras[name] = CameraPose(tuple(eye), tuple(tgt))
        n_dirt = self.scenario.num_dirt if self.scenario.num_dirt is not None else int(rng.integers(2, 5))
        cx, cy = self.layout["wipe"][:2]
        self._dirt_spots = []
        for k in range(n_dirt):
            # spread the stains over the wipe area in columns so they don't pile onto one spot
            fx = -1 + 2 * (k + 0.5) / max(n_dirt, 1)
            x = cx + fx * WIPE_HALF[0] * 0.75 + rng.uniform(-0.01, 0.01)
            y = cy + rng.uniform(-WIPE_HALF[1] * 0.6, WIPE_HALF[1] * 0.6)
            self._dirt_spots.append(((x, y), float(rng.uniform(0.018, 0.026))))
        self._extra_rng_seed = int(rng.integers(0, 2**31 - 1))
        self.noise_rng = np.random.default_rng(self._extra_rng_seed)

    def _particle_shapes(self) -> None:
        p, c = self.p, self.client
        r = self.config.particle_radius
        self._p_col = p.createCollisionShape(p.GEOM_SPHERE, radius=r, physicsClientId=c)
        self._p_vis = p.createVisualShape(
            p.GEOM_SPHERE, radius=r, rgbaColor=list(self.colours["juice"]) + [1], physicsClientId=c
        )

    # ------------------------------------------------------------------ world building
    def _table_pose(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        x, y, yaw = self.layout[key]
        return np.array([x, y, TABLE_TOP_Z]), quat_from_axis_angle([0, 0, 1], yaw)

    def _add_object(self, name: str, pos, quat) -> int:
        p, c = self.p, self.client
        rgba = list(self.colours[name]) + [1.0]
        maker = {"bottle": assets.make_bottle, "cup": assets.make_cup, "cloth": assets.make_cloth}[name]
        self._com[name] = assets.COM_OFFSET[name]
        com_pos = np.asarray(pos, float) + rotate(quat, self._com[name])
        if name == "bottle":
            body = maker(p, c, rgba, list(com_pos), list(quat), juice_rgb=self.colours["juice"], fill=0.0)
            self._bands_shown = 0
        else:
            body = maker(p, c, rgba, list(com_pos), list(quat))
        self.bodies[name] = body
        return body

    def _set_pose(self, name: str, pos, quat) -> None:
        """Place an object by its base frame (PyBullet itself positions bodies by their centre of mass)."""
        com_pos = np.asarray(pos, float) + rotate(quat, self._com[name])
        self.p.resetBasePositionAndOrientation(
            self.bodies[name], list(com_pos), list(quat), physicsClientId=self.client
        )

    def _build_stage(self, sc: Scenario) -> None:
        """Put the world in the nominal state after `sc.stage` task actions."""
        from . import poses  # skill geometry defines where the hand is after each action

        st = self.state
        stage = sc.stage
        self._set_arm(np.array(HOME_Q), FINGER_OPEN)
        present = set(sc.present)
        if "cup" in present:
            self._add_object("cup", *self._table_pose("cup"))
        if "bottle" in present:
            if stage in (1, 2):
                self._add_object("bottle", *self._table_pose("bottle"))
            else:
                key = "bottle" if stage == 0 else "bottle_place"
                self._add_object("bottle", *self._table_pose(key))
        if "cloth" in present:
            key = "cloth_place" if stage == 6 else "cloth"
            self._add_object("cloth", *self._table_pose(key))
        full = stage < 2 if sc.juice_in_bottle is None else sc.juice_in_bottle
        st.juice_left = self.config.num_particles if full and "bottle" in present else 0
        self._show_fill()
        # after wiping (stage >= 5) the table is clean unless the scenario asks for dirt explicitly
        n_dirt = len(self._dirt_spots) if stage < 5 or sc.num_dirt is not None else 0
        for (xy, radius) in self._dirt_spots[:n_dirt]:
            body = assets.make_dirt(self.p, self.client, list(self.colours["dirt"]) + [1], xy, radius)
            st.dirt.append(DirtPatch(body, xy, radius))
        if stage >= 2 and "cup" in present and sc.juice_in_bottle is None:
            self._fill_cup(self.config.num_particles)
        # arm posture and held object for the stage
        if stage in (1, 2) and "bottle" in present:
            grasp = poses.bottle_side_grasp(self)
            self._teleport_arm(*grasp, SIDE_Q)
            self._attach("bottle", finger=BOTTLE.radius)
            lift = poses.lifted(grasp, poses.LIFT_HEIGHT)
            if stage == 2:
                lift = poses.pour_pose(self, 0.0)
            self._teleport_arm(*lift, SIDE_Q)
        elif stage in (4, 5) and "cloth" in present:
            grasp = poses.cloth_top_grasp(self)
            self._teleport_arm(*grasp, HOME_Q)
            self._attach("cloth", finger=CLOTH.width / 2)
            self._teleport_arm(*poses.lifted(grasp, poses.LIFT_HEIGHT), HOME_Q)
        elif stage in (3, 6):
            key = "bottle_place" if stage == 3 else "cloth_place"
            pos, quat = self._table_pose(key)
            self._teleport_arm(*poses.top_pose(pos + np.array([0, 0, 0.3]), 0.0), HOME_Q)
        self._settle(30)

    def _fill_cup(self, n: int) -> None:
        """Juice already poured: particles dropped into the cup and allowed to settle."""
        pos, quat = self.pose("cup")
        r = self.config.particle_radius
        rings = []
        for k in range(n):
            layer, idx = divmod(k, 9)
            if idx == 0:
                rings.append((0.0, 0.0))
            ang = 2 * math.pi * idx / 8 + layer * 0.4
            rad = 0.0 if idx == 0 else CUP.inner_radius - r * 1.3
            local = [rad * math.cos(ang), rad * math.sin(ang), CUP.base + r * 1.1 + layer * 2.05 * r]
            self._spawn_particle(compose(pos, quat, local, [0, 0, 0, 1])[0], np.zeros(3))
        self._settle(60)

    def _settle(self, steps: int) -> None:
        for _ in range(steps):
            self.p.stepSimulation(physicsClientId=self.client)
        self._sleep_particles(force=True)

    # ------------------------------------------------------------------ arm
    def _set_arm(self, q_arm, finger: float) -> None:
        p, c = self.p, self.client
        for j, v in zip(ARM_JOINTS, q_arm):
            p.resetJointState(self.robot, j, float(v), physicsClientId=c)
        for j in FINGER_JOINTS:
            p.resetJointState(self.robot, j, float(finger), physicsClientId=c)
        self._q = np.array(q_arm, dtype=float)
        self._finger = float(finger)
        self._q_goal = self._q.copy()
        self._finger_goal = self._finger
        self._ee_cmd = None
        self._joint_cmd = None

    def arm_joints(self) -> np.ndarray:
        return self._q.copy()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        ls = self.p.getLinkState(self.robot, EE_LINK, computeForwardKinematics=True, physicsClientId=self.client)
        return np.array(ls[4]), np.array(ls[5])

    def _ik(self, pos, quat, rest, iterations: int = 3) -> np.ndarray:
        """IK with null-space lists over all 9 movable joints; refined by re-solving from the answer."""
        p, c = self.p, self.client
        saved = self._q.copy()
        rest_full = list(rest) + [self._finger, self._finger]
        q = saved
        for _ in range(iterations):
            sol = p.calculateInverseKinematics(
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
                physicsClientId=c,
            )
            q = np.clip(np.array(sol[:7]), self.lower[:7], self.upper[:7])
            for j, v in zip(ARM_JOINTS, q):
                p.resetJointState(self.robot, j, float(v), physicsClientId=c)
            got, _ = self.ee_pose()
            if np.linalg.norm(got - np.asarray(pos)) < 2e-3:
                break
        for j, v in zip(ARM_JOINTS, saved):
            p.resetJointState(self.robot, j, float(v), physicsClientId=c)
        return q

    def _reset_joints(self, q) -> None:
        for j, v in zip(ARM_JOINTS, q):
            self.p.resetJointState(self.robot, j, float(v), physicsClientId=self.client)

    def solve_ik(self, pos, quat, rest, steps: int = 12) -> np.ndarray:
        """Joint angles reaching (pos, quat) in the posture family of `rest`; the arm is not moved.

        IK is walked along a straight line from the rest posture's own pose: one far jump lands
        PyBullet's damped-least-squares IK in a wrong local solution.
        """
        from .geometry import slerp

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

    def _teleport_arm(self, pos, quat, rest) -> None:
        """Set-up only (not an executed motion): jump the arm to a pose, carrying any held object."""
        self._q = self.solve_ik(pos, quat, rest)
        self._reset_joints(self._q)
        self._q_goal = self._q.copy()
        self._ee_cmd = (np.asarray(pos, float), np.asarray(quat, float), tuple(rest))
        self._joint_cmd = None
        self._carry(np.zeros(3))

    def command_joints(self, q) -> None:
        """Set joint targets reached at the end of the next tick (joint-space motion)."""
        self._joint_cmd = np.asarray(q, dtype=float)
        self._ee_cmd = None

    def command(self, pos, quat, rest=HOME_Q, finger: float | None = None) -> None:
        """Set the end-effector target reached at the end of the next tick (and held after)."""
        self._ee_cmd = (np.asarray(pos, float), np.asarray(quat, float), tuple(rest))
        self._joint_cmd = None
        if finger is not None:
            self._finger_goal = float(finger)

    def set_gripper(self, finger: float) -> None:
        self._finger_goal = float(np.clip(finger, 0.0, FINGER_OPEN))

    # ------------------------------------------------------------------ grasping
    def _attach(self, name: str, finger: float) -> None:
        body = self.bodies[name]
        ee_pos, ee_quat = self.ee_pose()
        obj_pos, obj_quat = self.pose(name)
        self.state.held = name
        self.state.held_rel = relative(ee_pos, ee_quat, obj_pos, obj_quat)
        self.state.ever_held.add(name)
        self._finger = self._finger_goal = float(finger)
        for j in FINGER_JOINTS:
            self.p.resetJointState(self.robot, j, self._finger, physicsClientId=self.client)
        self.p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def graspable_between_fingers(self) -> str | None:
        """Which object (if any) lies between the open fingers right now (measured geometry)."""
        ee_pos, ee_quat = self.ee_pose()
        finger_axis = rotate(ee_quat, [0, 1, 0])
        for name in ("bottle", "cloth"):
            if name not in self.bodies or self.state.held == name:
                continue
            pos, quat = self.pose(name)
            local, _ = relative(pos, quat, ee_pos, [0, 0, 0, 1])
            up = rotate(quat, [0, 0, 1])
            if name == "bottle":
                radial = math.hypot(local[0], local[1])
                across = abs(float(np.dot(finger_axis, up)))
                if radial < 0.018 and 0.03 < local[2] < BOTTLE.body_height - 0.01 and across < 0.5:
                    return name
            else:
                y_axis = rotate(quat, [0, 1, 0])
                aligned = abs(float(np.dot(finger_axis, y_axis)))
                if (
                    abs(local[0]) < CLOTH.length / 2 - 0.01
                    and abs(local[1]) < 0.015
                    and -0.005 < local[2] < CLOTH.thickness + 0.02
                    and aligned > 0.85
                ):
                    return name
        return None

    def close_gripper_and_grasp(self) -> str | None:
        """Close the fingers; if an object is between them it is grasped. Returns what was grasped."""
        name = self.graspable_between_fingers()
        if name is None:
            self.set_gripper(0.0)
            return None
        self._attach(name, BOTTLE.radius if name == "bottle" else CLOTH.width / 2)
        self.state.events.append((self.state.tick, f"grasp {name}"))
        return name

    def release(self, open_gripper: bool = True) -> str | None:
        """Let go of the held object (it keeps the hand's current velocity)."""
        name = self.state.held
        self.state.held = None
        self.state.held_rel = None
        if open_gripper:
            self.set_gripper(FINGER_OPEN)
        if name is not None:
            self.state.events.append((self.state.tick, f"release {name}"))
        return name

    def _carry(self, velocity: np.ndarray) -> None:
        st = self.state
        if st.held is None or st.held not in self.bodies:
            return
        ee_pos, ee_quat = self.ee_pose()
        pos, quat = compose(ee_pos, ee_quat, *st.held_rel)
        body = self.bodies[st.held]
        self._set_pose(st.held, pos, quat)
        self.p.resetBaseVelocity(body, list(velocity), [0, 0, 0], physicsClientId=self.client)

    # ------------------------------------------------------------------ time
    def push_displacement(self) -> np.ndarray:
        total = np.zeros(3)
        for push in self.state.pushes:
            total += push.force / PUSH_STIFFNESS
        return total

    def tick(self) -> None:
        """Advance one control tick (1/fps of sim time): arm motion, physics substeps, juice, wiping."""
        p, c, st = self.p, self.client, self.state
        if self._ee_cmd is not None:
            pos, quat, rest = self._ee_cmd
            self._q_goal = self._ik(pos + self.push_displacement(), quat, rest)
        elif self._joint_cmd is not None:
            self._q_goal = self._joint_cmd.copy()
            if st.pushes:
                pos, quat = self.forward_kinematics(self._joint_cmd)
                self._q_goal = self._ik(pos + self.push_displacement(), quat, tuple(self._joint_cmd))
        q0, f0 = self._q.copy(), self._finger
        q1, f1 = self._q_goal.copy(), self._finger_goal
        prev_ee, _ = self.ee_pose()
        n = self.substeps
        for i in range(n):
            a = (i + 1) / n
            q = q0 + a * (q1 - q0)
            f = f0 + a * (f1 - f0)
            for j, v in zip(ARM_JOINTS, q):
                p.resetJointState(self.robot, j, float(v), physicsClientId=c)
            for j in FINGER_JOINTS:
                p.resetJointState(self.robot, j, float(f), physicsClientId=c)
            if st.held is not None:
                ee, _ = self.ee_pose()
                self._carry((ee - prev_ee) / self.dt)
                prev_ee = ee
            if i % 3 == 0:
                self._emit_juice(3 * self.dt)
            p.stepSimulation(physicsClientId=c)
            if i % 4 == 3:
                self._wipe()
        self._q, self._finger = q1, f1
        for push in st.pushes:
            push.ticks_left -= 1
        st.pushes = [push for push in st.pushes if push.ticks_left > 0]
        self._sleep_particles()
        st.tick += 1

    # ------------------------------------------------------------------ juice
    def bottle_mouth(self) -> tuple[np.ndarray, np.ndarray]:
        pos, quat = self.pose("bottle")
        up = rotate(quat, [0, 0, 1])
        return pos + up * BOTTLE.mouth_height, up

    def _spawn_particle(self, pos, vel) -> int:
        p, c = self.p, self.client
        body = p.createMultiBody(
            baseMass=0.003,
            baseCollisionShapeIndex=self._p_col,
            baseVisualShapeIndex=self._p_vis,
            basePosition=list(pos),
            physicsClientId=c,
        )
        p.changeDynamics(
            body, -1, lateralFriction=0.3, restitution=0.0, rollingFriction=0.002,
            linearDamping=0.1, physicsClientId=c,
        )
        p.resetBaseVelocity(body, list(vel), [0, 0, 0], physicsClientId=c)
        self.state.particles.append(body)
        return body

    def _emit_juice(self, dt: float) -> None:
        st = self.state
        if st.juice_left <= 0 or "bottle" not in self.bodies:
            return
        mouth, up = self.bottle_mouth()
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(up[2])))))
        fill = st.juice_left / max(self.config.num_particles, 1)
        threshold = 55.0 + 45.0 * (1.0 - fill)  # a fuller bottle pours at a smaller tilt
        if tilt <= threshold:
            st.flow_credit = 0.0
            return
        st.flow_credit += min(40.0, 1.5 * (tilt - threshold)) * dt
        while st.flow_credit >= 1.0 and st.juice_left > 0:
            st.flow_credit -= 1.0
            st.juice_left -= 1
            jitter = self.noise_rng.uniform(-0.004, 0.004, 3)
            pos = mouth + up * (self.config.particle_radius * 1.2) + jitter
            vel = up * 0.12
            self._spawn_particle(pos, vel)
        self._show_fill()

    def _show_fill(self) -> None:
        """Colour the bottle's body bands to its juice level (the bottle is opaque otherwise)."""
        if "bottle" not in self.bodies:
            return
        bands = assets.fill_bands(self.state.juice_left / max(self.config.num_particles, 1))
        if bands == self._bands_shown:
            return
        glass = self.colours["bottle"]
        for k in range(assets.BOTTLE_BANDS):
            self.p.changeVisualShape(
                self.bodies["bottle"], -1, shapeIndex=k,
                rgbaColor=assets.bottle_band_colour(glass, self.colours["juice"], k < bands),
                physicsClientId=self.client,
            )
        self._bands_shown = bands

    def _sleep_particles(self, force: bool = False) -> None:
        p, c, st = self.p, self.client, self.state
        for body in st.particles:
            if body in st.asleep:
                continue
            lin, _ = p.getBaseVelocity(body, physicsClientId=c)
            if force or np.linalg.norm(lin) < 0.02:
                st.particle_still[body] = st.particle_still.get(body, 0) + 1
                if force or st.particle_still[body] >= 3:
                    # static from now on: settled juice costs the solver nothing
                    p.changeDynamics(body, -1, mass=0.0, physicsClientId=c)
                    p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
                    st.asleep.add(body)
            else:
                st.particle_still[body] = 0

    def particle_positions(self) -> np.ndarray:
        p, c = self.p, self.client
        if not self.state.particles:
            return np.zeros((0, 3))
        return np.array([p.getBasePositionAndOrientation(b, physicsClientId=c)[0] for b in self.state.particles])

    # ------------------------------------------------------------------ wiping
    def cloth_on_table(self) -> bool:
        if "cloth" not in self.bodies:
            return False
        pos, quat = self.pose("cloth")
        return pos[2] < TABLE_TOP_Z + 0.006 and tilt_angle(quat) < math.radians(15)

    def _wipe(self) -> None:
        st = self.state
        if st.held != "cloth" or not self.cloth_on_table():
            return
        pos, quat = self.pose("cloth")
        hx, hy = CLOTH.length / 2, CLOTH.width / 2
        keep = []
        for patch in st.dirt:
            local, _ = relative(pos, quat, [patch.xy[0], patch.xy[1], TABLE_TOP_Z], [0, 0, 0, 1])
            # a stain goes once the cloth has covered its centre and most of its area
            if abs(local[0]) < hx - patch.radius * 0.3 and abs(local[1]) < hy + patch.radius * 0.1:
                self.p.removeBody(patch.body, physicsClientId=self.client)
                st.events.append((st.tick, "wiped stain"))
            else:
                keep.append(patch)
        st.dirt = keep
        kept_particles = []
        for body in st.particles:
            bpos = self.p.getBasePositionAndOrientation(body, physicsClientId=self.client)[0]
            local, _ = relative(pos, quat, bpos, [0, 0, 0, 1])
            if bpos[2] < TABLE_TOP_Z + 0.03 and abs(local[0]) < hx and abs(local[1]) < hy:
                self.p.removeBody(body, physicsClientId=self.client)
            else:
                kept_particles.append(body)
        st.particles = kept_particles

    # ------------------------------------------------------------------ queries
    def has(self, name: str) -> bool:
        return name in self.bodies

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        if name == "table":
            return np.array([*assets.TABLE_POS[:2], TABLE_TOP_Z]), np.array([0, 0, 0, 1.0])
        body = self.bodies[name]
        pos, quat = self.p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        quat = np.array(quat)
        return np.array(pos) - rotate(quat, self._com[name]), quat

    def velocity(self, name: str) -> np.ndarray:
        lin, _ = self.p.getBaseVelocity(self.bodies[name], physicsClientId=self.client)
        return np.array(lin)

    def contact(self, name_a: str, name_b: str) -> bool:
        a = self.table if name_a == "table" else self.bodies.get(name_a)
        b = self.table if name_b == "table" else self.bodies.get(name_b)
        if a is None or b is None:
            return False
        return bool(self.p.getContactPoints(a, b, physicsClientId=self.client))

    @property
    def held(self) -> str | None:
        return self.state.held

    @property
    def fps(self) -> float:
        return self.config.fps

    # ------------------------------------------------------------------ rendering
    def render(self) -> dict[str, np.ndarray]:
        """One RGB frame (H x W x 3 uint8) per camera."""
        p, c = self.p, self.client
        h, w = self.config.image_size
        proj = p.computeProjectionMatrixFOV(self.config.fov_deg, w / h, 0.05, 5.0)
        out = {}
        for name, cam in self.cameras.items():
            view = p.computeViewMatrix(cam.eye, cam.target, [0, 0, 1])
            img = p.getCameraImage(
                w,
                h,
                view,
                proj,
                renderer=self._renderer,
                shadow=1 if self.config.shadows else 0,
                lightDirection=list(self.light_direction),
                lightAmbientCoeff=0.55,
                lightDiffuseCoeff=0.5,
                lightSpecularCoeff=0.05,
                flags=p.ER_NO_SEGMENTATION_MASK,
                physicsClientId=c,
            )
            rgba = np.asarray(img[2], dtype=np.uint8).reshape(h, w, 4)
            out[name] = np.ascontiguousarray(rgba[:, :, :3])
        return out

    # ------------------------------------------------------------------ perturbations
    def remove_object(self, name: str) -> bool:
        """Take an object out of the scene (a person removes it). Returns False if it was not there."""
        if name not in self.bodies:
            return False
        if self.state.held == name:
            self.release(open_gripper=True)
        self.p.removeBody(self.bodies.pop(name), physicsClientId=self.client)
        if name == "bottle":
            self.state.juice_left = 0
        self.state.events.append((self.state.tick, f"removed {name}"))
        return True

    def push_arm(self, force, ticks: int) -> None:
        """A person pushes the hand with `force` (N, world frame) for `ticks` control ticks."""
        self.state.pushes.append(Push(np.asarray(force, dtype=float), int(ticks)))
        self.state.events.append((self.state.tick, f"push {list(np.round(force, 1))} x{ticks}"))

    def offset_next_grasp(self, offset) -> None:
        """The next grasp approach is aimed `offset` (m, world) away from the object: a grasp miss."""
        self.state.grasp_offset = np.asarray(offset, dtype=float)
        self.state.events.append((self.state.tick, f"grasp offset {list(np.round(offset, 3))}"))

    def take_grasp_offset(self) -> np.ndarray:
        off = self.state.grasp_offset
        self.state.grasp_offset = None
        return np.zeros(3) if off is None else off

    def drop_held(self) -> str | None:
        """The held object slips out of the hand."""
        name = self.release(open_gripper=True)
        if name is not None:
            self.state.events.append((self.state.tick, f"dropped {name}"))
        return name

    def knock_over(self, name: str = "bottle", direction=None) -> bool:
        """Topple an object (a person or the arm bumps it) with a sideways impulse at its top."""
        if name not in self.bodies:
            return False
        if self.state.held == name:
            self.release(open_gripper=True)
        if direction is None:  # away from the robot, give or take
            ang = float(self.noise_rng.uniform(-1.2, 1.2))
            direction = np.array([math.cos(ang), math.sin(ang), 0.0])
        d = np.asarray(direction, dtype=float)
        d[2] = 0.0
        d /= np.linalg.norm(d) + 1e-12
        spin = np.cross([0, 0, 1], d) * 10.0
        self.p.resetBaseVelocity(self.bodies[name], list(d * 0.5), list(spin), physicsClientId=self.client)
        self.state.events.append((self.state.tick, f"knocked over {name}"))
        return True

    def remove_cup(self) -> bool:
        return self.remove_object("cup")
