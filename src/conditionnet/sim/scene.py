"""The bartending world: a Franka Panda on a table with a bottle of juice, a cup, a cloth and dirt.

`TableScene` is what every task's world shares (the Panda, the table, the parts below); `BartendingScene`
adds the bartending objects. One scene owns one PyBullet `DIRECT` client (headless; several scenes may coexist in one
process). Time advances in control ticks of 1/fps seconds; each tick runs `substeps` physics steps.
The scene is what skills, measurements, the generator and the monitor talk to; it owns one of each
of its parts, and its methods hand over to them:

- `scene.arm` (`arm.PandaArm`): IK, joint and Cartesian commands, the joint sweep of a tick;
- `scene.grasp` (`grasp.Grasp`): grasping what lies between the fingers, carrying it, letting go;
- `scene.juice` (`liquid.Juice`): the juice, poured as particles;
- `scene.wiping` (`wiping.Wiping`): the stains, and the held cloth that removes them;
- `scene.renderer` (`camera.Renderer`): the camera frames;
- `scene.perturbations` (`perturbations.ScenePerturbations`): pushes, removals, drops, knocks.

Each episode's random draws are made by `layout.draw_episode`, and `stage.build_stage` sets the world
up as it is after the scenario's first task actions. Modelling choices: docs/simulation.md.
"""

from __future__ import annotations

import numpy as np

from . import assets
from .arm import FINGER_OPEN, HOME_Q, SIDE_Q, PandaArm, PandaUrdf
from .assets import COM_OFFSET, TABLE_TOP_Z
from .camera import DEFAULT_CAMERAS, CameraPose, Renderer
from .config import Randomization, Scenario, SceneConfig
from .geometry import rotate
from .grasp import BARTENDING_GRASPABLES, Grasp
from .layout import WIPE_HALF, draw_episode
from .liquid import Juice
from .perturbations import PUSH_STIFFNESS, ScenePerturbations
from .pybullet_output import suppress_c_output, suppress_c_stdout
from .stage import build_stage
from .state import SceneState
from .wiping import Wiping

GRAVITY = -9.81

# the scene's constants and types, defined in its parts, are importable from here too
__all__ = [
    "DEFAULT_CAMERAS",
    "FINGER_OPEN",
    "HOME_Q",
    "PUSH_STIFFNESS",
    "SIDE_Q",
    "WIPE_HALF",
    "BartendingScene",
    "CameraPose",
    "SceneState",
    "TableScene",
]


class TableScene:
    """A Panda on a table in a headless PyBullet client, with the parts every task's scene shares: the arm,
    the grasp, poured particles, the cameras and the perturbations. A task's scene (`BartendingScene`, the
    tabletop suite's `sim.tabletop.TabletopScene`) sets up its objects in `_set_up` and names what it grasps
    (`GRASPABLES`) and where each object's centre of mass lies (`COM_OFFSET`). Use as a context manager or
    call `close()`."""

    GRASPABLES: dict = {}
    COM_OFFSET: dict[str, tuple[float, float, float]] = {}

    def __init__(
        self,
        config: SceneConfig | None = None,
        seed: int = 0,
        scenario=None,
        randomization: Randomization | None = None,
    ):
        with suppress_c_output(stderr=True):  # pybullet prints its build time on import
            import pybullet as p  # imported here so `conditionnet.sim` imports without pybullet

        self.p = p
        self.config = config or SceneConfig()
        self.randomization = randomization or Randomization()
        self.substeps = self.config.substeps
        self.dt = 1.0 / self.config.physics_hz
        self._urdf = PandaUrdf(self.config.robot_visual)
        with suppress_c_stdout():
            self.client = p.connect(p.DIRECT)
        self.renderer = Renderer(p, self.client, self.config)
        self.grasp = Grasp(self, self.GRASPABLES)
        self.wiping = None  # a scene with stains to wipe sets its `wiping.Wiping`
        self.perturbations = ScenePerturbations(self)
        self.bodies: dict[str, int] = {}
        self.state = SceneState()
        self.reset(seed, scenario)

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        if self.client is not None:
            try:
                self.p.disconnect(physicsClientId=self.client)
            except Exception:
                pass
            self.client = None
        self._urdf.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    def reset(self, seed: int = 0, scenario=None) -> None:
        """Rebuild the world for a new episode: randomised from `seed`, starting in `scenario`."""
        self.seed = int(seed)
        self.scenario = scenario or self._default_scenario()
        self.rng = np.random.default_rng(self.seed)
        self.state = SceneState()
        self.bodies = {}
        self._load_table_and_robot()
        self._set_up()

    def _default_scenario(self):
        raise NotImplementedError

    def _set_up(self) -> None:
        """Draw the episode from `self.rng` and build the world of `self.scenario` (table and robot loaded)."""
        raise NotImplementedError

    def _load_table_and_robot(self) -> None:
        p, c = self.p, self.client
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
            self.robot = p.loadURDF(self._urdf.path(), [0, 0, TABLE_TOP_Z], useFixedBase=True, physicsClientId=c)
        self.arm = PandaArm(p, c, self.robot, recolour=self.config.robot_visual == "collision")

    def _use_draw(self, draw) -> None:
        """Keep an episode's draws (`layout.EpisodeDraw` or a task's own with the same fields)."""
        self.layout = draw.layout  # spot name -> (x, y, yaw)
        self.colours = draw.colours
        self.light_direction = draw.light_direction
        self.cameras = draw.cameras
        self.distractors = draw.distractors
        self.noise_rng = np.random.default_rng(draw.noise_seed)
        self.p.changeVisualShape(
            self.table, -1, rgbaColor=list(self.colours["table"]) + [1], physicsClientId=self.client
        )

    # ------------------------------------------------------------------ time
    def tick(self) -> None:
        """Advance one control tick (1/fps of sim time): arm motion, physics substeps, juice, wiping."""
        st = self.state
        self.arm.aim(self.perturbations.push_displacement() if st.pushes else None)
        prev_ee, _ = self.arm.ee_pose()
        n = self.substeps
        for i in range(n):
            self.arm.sweep((i + 1) / n)
            if st.held is not None:
                ee, _ = self.arm.ee_pose()
                self.grasp.carry((ee - prev_ee) / self.dt)
                prev_ee = ee
            if i % 3 == 0:
                self.juice.emit(3 * self.dt)
            self.p.stepSimulation(physicsClientId=self.client)
            if self.wiping is not None and i % 4 == 3:
                self.wiping.wipe()
        self.arm.arrive()
        self.perturbations.age_pushes()
        self.juice.sleep_settled()
        st.tick += 1

    # ------------------------------------------------------------------ queries
    def has(self, name: str) -> bool:
        return name in self.bodies

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """An object's base frame (bottom centre): position and quaternion (x, y, z, w)."""
        if name == "table":
            return np.array([*assets.TABLE_POS[:2], TABLE_TOP_Z]), np.array([0, 0, 0, 1.0])
        pos, quat = self.p.getBasePositionAndOrientation(self.bodies[name], physicsClientId=self.client)
        quat = np.array(quat)
        return np.array(pos) - rotate(quat, self.COM_OFFSET[name]), quat

    def place(self, name: str, pos, quat) -> None:
        """Place an object by its base frame (PyBullet itself positions bodies by their centre of mass)."""
        com_pos = np.asarray(pos, float) + rotate(quat, self.COM_OFFSET[name])
        self.p.resetBasePositionAndOrientation(
            self.bodies[name], list(com_pos), list(quat), physicsClientId=self.client
        )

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

    @property
    def renderer_name(self) -> str:
        return self.renderer.name

    def render(self) -> dict[str, np.ndarray]:
        """One RGB frame (H x W x 3 uint8) per camera."""
        return self.renderer.render(self.cameras, self.light_direction)

    def particle_positions(self) -> np.ndarray:
        return self.juice.positions()

    # ------------------------------------------------------------------ arm and grasp
    def arm_joints(self) -> np.ndarray:
        return self.arm.joints()

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Pose of the Panda's grasp target (between the fingertips)."""
        return self.arm.ee_pose()

    def solve_ik(self, pos, quat, rest, steps: int = 12) -> np.ndarray:
        return self.arm.solve_ik(pos, quat, rest, steps)

    def forward_kinematics(self, q) -> tuple[np.ndarray, np.ndarray]:
        return self.arm.forward_kinematics(q)

    def command_joints(self, q) -> None:
        self.arm.command_joints(q)

    def command(self, pos, quat, rest=HOME_Q, finger: float | None = None) -> None:
        self.arm.command(pos, quat, rest, finger)

    def set_gripper(self, finger: float) -> None:
        self.arm.set_gripper(finger)

    def graspable_between_fingers(self) -> str | None:
        return self.grasp.between_fingers()

    def close_gripper_and_grasp(self) -> str | None:
        return self.grasp.close_and_grasp()

    def release(self, open_gripper: bool = True) -> str | None:
        return self.grasp.release(open_gripper)

    # ------------------------------------------------------------------ perturbations
    def remove_object(self, name: str) -> bool:
        return self.perturbations.remove_object(name)

    def push_arm(self, force, ticks: int) -> None:
        self.perturbations.push_arm(force, ticks)

    def push_displacement(self) -> np.ndarray:
        return self.perturbations.push_displacement()

    def offset_next_grasp(self, offset) -> None:
        self.perturbations.offset_next_grasp(offset)

    def take_grasp_offset(self) -> np.ndarray:
        return self.perturbations.take_grasp_offset()

    def drop_held(self) -> str | None:
        return self.perturbations.drop_held()

    def knock_over(self, name: str, direction=None) -> bool:
        return self.perturbations.knock_over(name, direction)


class BartendingScene(TableScene):
    """The bartending world: a bottle of juice, a cup, a cloth and stains (docs/simulation.md)."""

    SIMULATOR = "bartending"  # its entry in `sim.simulators`
    GRASPABLES = BARTENDING_GRASPABLES
    COM_OFFSET = COM_OFFSET

    def _default_scenario(self) -> Scenario:
        return Scenario()

    def _set_up(self) -> None:
        self.wiping = Wiping(self)
        draw = draw_episode(self.config, self.randomization, self.scenario, self.rng)
        self._use_draw(draw)
        self.dirt_spots = draw.dirt_spots
        self.arm.motors_off()
        self.juice = Juice(self)
        build_stage(self, self.scenario)
        for d in self.distractors:
            assets.make_distractor(self.p, self.client, d)

    def bottle_mouth(self) -> tuple[np.ndarray, np.ndarray]:
        return self.juice.bottle_mouth()

    def cloth_on_table(self) -> bool:
        return self.wiping.cloth_on_table()

    def remove_cup(self) -> bool:
        return self.perturbations.remove_object("cup")
