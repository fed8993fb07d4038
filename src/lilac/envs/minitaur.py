"""``lilac/MinitaurMass-v0``: the Minitaur Mass DP-MDP (Appendix A.4) on PyBullet's Minitaur.

The robot is the URDF that ``pybullet_data`` ships (``quadruped/minitaur.urdf``), simulated the way
PyBullet's stock ``MinitaurBulletEnv`` simulates it with its accurate DC motor model, but without its
domain randomizer: substeps of 0.002 s with 60 solver iterations, gravity 10 m/s^2, self-collision,
a point-to-point constraint closing each leg's five-bar linkage, and motors driven in torque mode by
the motor model below. One environment step is 5 substeps (0.01 s); an episode is 100 steps (1 s)
and never terminates early, as the paper's episodes are all 100 steps long.

We drive PyBullet directly rather than load ``pybullet_envs.bullet.minitaur``: importing that module
runs ``pybullet_envs/__init__``, which needs the old ``gym``, and loading its files around the package
would tie us to their layout and relative imports. What we need of them is small (the motor ids and
directions, the standing pose, the knee constraints, the DC motor model and the leg model), and
owning it lets each substep read and command all eight motors in one call each.

Task (``{"mass": m}``, shape ()): m = 1.0 + 0.75 sin(0.3 i), i the episode index from 1, is a factor
on the URDF's base mass (3.0 kg, read with ``getDynamicsInfo``): each reset sets the base's mass to
3.0 m kg, so m spans 0.25 to 1.75 of nominal, the paper's "increasing and decreasing payloads". Read
as kilograms, m = 0.25 would be a body lighter than its own legs (3.0 kg together). PyBullet rescales
the base's inertia with its mass. The mass persists across soft resets, so it is set at every reset.

State (24-d): the 8 motor angles (rad), 8 motor velocities (rad/s) and 8 motor torques (N m), in
``MOTOR_NAMES`` order and in the motors' own sign convention (``MOTOR_DIRECTION``), as the stock env
observes them. PyBullet reports no torque for joints under torque control, so the torques are, as in
the stock env, the motor model's sensed torque for the last substep's command.

Action (8-d, in [-1, 1]): the desired motor angles through the stock env's leg model (its default,
with action bound 1). For leg k (front left, back left, front right, back right), ``a[k]`` swings the
leg, turning its two motors opposite ways by pi/4 a[k] (a > 0 moves the foot forward), and
``a[4 + k]`` sets its extension, turning both motors by -pi/4 a[4 + k] from 0.625 pi (a > 0 draws
the foot up towards the hip). A motor's desired angle thus stays within [0.125 pi, 1.125 pi]; the
reset's standing pose (every motor at pi/2) is a[k] = 0, a[4 + k] = 0.5. Actions outside [-1, 1]
are clipped.

Reward: r_t = 0.3 - |0.3 - v| - 0.01 ||a_t - 2 a_{t-1} + a_{t-2}||_1, with v the base's world x
velocity (m/s) at the end of the step and a the clipped action in [-1, 1] units (before the leg
model), a_{t-1} = a_{t-2} = 0 at an episode's start.

Resets are soft (the URDF is loaded once, at construction): they set the mass, put the base and every
joint back in the standing pose, and hold that pose for 100 substeps, as the stock env does, so that
an episode starts with the robot standing rather than dropping onto the ground. Resets are
deterministic; so that contacts after one, and so trajectories, do not depend on earlier episodes,
PyBullet sorts its overlapping pairs deterministically.

Left out of the stock env besides the randomizer: its fall termination, its overheat protection
(which cuts a motor after more than 1 s of continuous torque above 2.45 N m, about an episode's
length), and the base orientation in the observation, which the paper's state does not list.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from lilac.envs.core import DPMDPEnv, TaskSpec
from lilac.envs.quiet import native_stdout_silenced

with native_stdout_silenced():
    import pybullet
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient
from lilac.envs.schedules import FunctionSchedule, ScheduleLike, Task, sinusoid

EPISODE_STEPS = 100
SUBSTEPS = 5
SUBSTEP_SECONDS = 0.002
SOLVER_ITERATIONS = 60
GRAVITY = 10.0
#: Substeps the robot holds its standing pose at each reset.
SETTLE_SUBSTEPS = 100
TARGET_VELOCITY = 0.3
ACCELERATION_WEIGHT = 0.01

MASS_SPEC = TaskSpec(shapes={"mass": ()}, low={"mass": 0.25}, high={"mass": 1.75})

LEGS = ("front_left", "back_left", "front_right", "back_right")
MOTOR_NAMES = tuple(f"motor_{leg}{side}_joint" for leg in LEGS for side in "LR")
KNEE_NAMES = tuple(f"knee_{leg}{side}_link" for leg in LEGS for side in "LR")
#: The left motors turn the other way round: this maps joint angles to the motors' convention.
MOTOR_DIRECTION = np.array([-1.0, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 1.0])
STANDING_MOTOR_ANGLE = math.pi / 2
STANDING_KNEE_ANGLE = -2.1834
#: Where each leg's two lower links meet, in the right and the left knee link's frame.
KNEE_POINT_RIGHT = (0.0, 0.005, 0.2)
KNEE_POINT_LEFT = (0.0, 0.01, 0.2)
BASE_START_POSITION = (0.0, 0.0, 0.2)

# The leg model: motor i belongs to leg i // 2; a swing turns a leg's two motors opposite ways,
# mirrored on the right legs.
_MOTOR_LEG = np.arange(8) // 2
_SWING_SIGN = np.array([1.0, -1.0, 1.0, -1.0, -1.0, 1.0, -1.0, 1.0])
LEG_MODEL_SCALE = math.pi / 4
#: Extension action offset that keeps the linkage away from its singular, fully stretched pose.
EXTENSION_OFFSET = 1.5

# PyBullet's accurate DC motor model for the Minitaur, with the gains the stock env passes it.
MOTOR_KP = 1.0
MOTOR_KD = 0.02
MOTOR_VOLTAGE = 16.0
MOTOR_RESISTANCE = 0.186
MOTOR_TORQUE_CONSTANT = 0.0954
#: The motor controller's diodes clip the net voltage.
VOLTAGE_CLIP = 50.0
SENSED_TORQUE_LIMIT = 5.7
#: Measured torque (N m) against current (A): the motor saturates well before its linear model would.
_CURRENT_TABLE = np.array([0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
_TORQUE_TABLE = np.array([0.0, 1.0, 1.9, 2.45, 3.0, 3.25, 3.5])

RENDER_SIZE = 256


def mass_schedule() -> FunctionSchedule:
    """The paper's m(i) = 1.0 + 0.75 sin(0.3 i), a factor on the nominal base mass."""
    mass = sinusoid(1.0, 0.75, 0.3)
    return FunctionSchedule(lambda index: {"mass": mass(index)}, description="mass = 1.0 + 0.75 sin(0.3 i)")


def leg_model(action: np.ndarray) -> np.ndarray:
    """Desired motor angles for an action of 4 swings then 4 extensions, each in [-1, 1]."""
    return (math.pi - LEG_MODEL_SCALE * (action[4 + _MOTOR_LEG] + EXTENSION_OFFSET)
            + LEG_MODEL_SCALE * _SWING_SIGN * action[_MOTOR_LEG])


def motor_torques(desired: np.ndarray, angles: np.ndarray,
                  velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The DC motor model: (torque applied, torque sensed) for desired angles, in the motors' convention.

    A PD law sets the PWM duty cycle; the back-EMF of the turning motor lowers the net voltage, and
    the current it drives maps to torque through the measured saturation curve. The sensor reads the
    torque the duty cycle alone would give.
    """
    pwm = np.clip(MOTOR_KP * (desired - angles) - MOTOR_KD * velocities, -1.0, 1.0)
    sensed = np.clip(MOTOR_TORQUE_CONSTANT * pwm * MOTOR_VOLTAGE / MOTOR_RESISTANCE,
                     -SENSED_TORQUE_LIMIT, SENSED_TORQUE_LIMIT)
    net_voltage = np.clip(pwm * MOTOR_VOLTAGE - MOTOR_TORQUE_CONSTANT * velocities,
                          -VOLTAGE_CLIP, VOLTAGE_CLIP)
    current = net_voltage / MOTOR_RESISTANCE
    applied = np.sign(current) * np.interp(np.abs(current), _CURRENT_TABLE, _TORQUE_TABLE)
    return applied, sensed


def minitaur_reward(velocity: float, action: np.ndarray, previous: np.ndarray,
                    before_previous: np.ndarray) -> float:
    """r = 0.3 - |0.3 - v| - 0.01 ||a_t - 2 a_{t-1} + a_{t-2}||_1."""
    acceleration = np.abs(action - 2.0 * previous + before_previous).sum()
    return TARGET_VELOCITY - abs(TARGET_VELOCITY - velocity) - ACCELERATION_WEIGHT * float(acceleration)


class MinitaurMassEnv(DPMDPEnv):
    """The Minitaur running towards 0.3 m/s while its base mass changes from episode to episode."""

    spec_of_task = MASS_SPEC

    def __init__(self, schedule: ScheduleLike | None = None, oracle: bool = False,
                 oracle_noise: float | Sequence[float] = 0.0, episode_steps: int = EPISODE_STEPS,
                 render_mode: str | None = None):
        unbounded = np.full(8, np.inf)
        torque_limit = np.full(8, SENSED_TORQUE_LIMIT)
        high = np.concatenate([unbounded, unbounded, torque_limit]).astype(np.float32)
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(8,), dtype=np.float32)
        self._init_lifetime(schedule if schedule is not None else mass_schedule(), oracle,
                            episode_steps, render_mode, oracle_noise)
        with native_stdout_silenced():
            self._client: BulletClient | None = BulletClient(connection_mode=pybullet.DIRECT)
        self._load_world()
        self._angles = np.zeros(8)
        self._velocities = np.zeros(8)
        self._sensed = np.zeros(8)
        self._previous_action = np.zeros(8)
        self._before_previous_action = np.zeros(8)

    def _load_world(self) -> None:
        client = self._client
        # Without deterministic pair order, contacts after a soft reset depend on earlier episodes.
        client.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS,
                                         deterministicOverlappingPairs=1)
        client.setTimeStep(SUBSTEP_SECONDS)
        client.setGravity(0.0, 0.0, -GRAVITY)
        data = pybullet_data.getDataPath()
        client.loadURDF(f"{data}/plane.urdf")
        self.robot = client.loadURDF(f"{data}/quadruped/minitaur.urdf", BASE_START_POSITION,
                                     flags=pybullet.URDF_USE_SELF_COLLISION)
        joints = {client.getJointInfo(self.robot, j)[1].decode(): j
                  for j in range(client.getNumJoints(self.robot))}
        self.motor_ids = [joints[name] for name in MOTOR_NAMES]
        self.knee_ids = [joints[name] for name in KNEE_NAMES]
        for leg in LEGS:
            client.createConstraint(self.robot, joints[f"knee_{leg}R_link"], self.robot,
                                    joints[f"knee_{leg}L_link"], pybullet.JOINT_POINT2POINT, (0.0, 0.0, 0.0),
                                    KNEE_POINT_RIGHT, KNEE_POINT_LEFT)
        # PyBullet's default velocity motors would brake the motors we drive by torque and the knees,
        # which are passive: switch them off.
        free = self.motor_ids + self.knee_ids
        client.setJointMotorControlArray(self.robot, free, pybullet.VELOCITY_CONTROL,
                                         targetVelocities=[0.0] * len(free), forces=[0.0] * len(free))
        self.nominal_base_mass = client.getDynamicsInfo(self.robot, -1)[0]

    def _read_motors(self) -> None:
        states = self._client.getJointStates(self.robot, self.motor_ids)
        self._angles = np.array([s[0] for s in states]) * MOTOR_DIRECTION
        self._velocities = np.array([s[1] for s in states]) * MOTOR_DIRECTION

    def _drive(self, desired: np.ndarray, substeps: int) -> None:
        client = self._client
        for _ in range(substeps):
            applied, self._sensed = motor_torques(desired, self._angles, self._velocities)
            client.setJointMotorControlArray(self.robot, self.motor_ids, pybullet.TORQUE_CONTROL,
                                             forces=applied * MOTOR_DIRECTION)
            client.stepSimulation()
            self._read_motors()

    def _state(self) -> np.ndarray:
        return np.concatenate([self._angles, self._velocities, self._sensed])

    def _reset_sim(self, task: Task) -> np.ndarray:
        mass = float(task["mass"])
        if mass <= 0.0:
            raise ValueError(f"schedule {self.lifetime.schedule!r} yielded a non-positive mass factor {mass}")
        client = self._client
        client.changeDynamics(self.robot, -1, mass=self.nominal_base_mass * mass)
        client.resetBasePositionAndOrientation(self.robot, BASE_START_POSITION, (0.0, 0.0, 0.0, 1.0))
        client.resetBaseVelocity(self.robot, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        for motor, knee, direction in zip(self.motor_ids, self.knee_ids, MOTOR_DIRECTION):
            client.resetJointState(self.robot, motor, direction * STANDING_MOTOR_ANGLE, targetVelocity=0.0)
            client.resetJointState(self.robot, knee, direction * STANDING_KNEE_ANGLE, targetVelocity=0.0)
        self._read_motors()
        self._drive(np.full(8, STANDING_MOTOR_ANGLE), SETTLE_SUBSTEPS)
        self._previous_action = np.zeros(8)
        self._before_previous_action = np.zeros(8)
        return self._state()

    def _step_sim(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self._drive(leg_model(action), SUBSTEPS)
        velocity = self._client.getBaseVelocity(self.robot)[0][0]
        reward = minitaur_reward(velocity, action, self._previous_action, self._before_previous_action)
        self._before_previous_action, self._previous_action = self._previous_action, action
        return self._state(), reward, False

    def render(self) -> np.ndarray | None:
        """A 256x256 view from behind the robot's right side, following it as it runs (+x to the right)."""
        if self.render_mode != "rgb_array":
            return None
        client = self._client
        position, _ = client.getBasePositionAndOrientation(self.robot)
        view = client.computeViewMatrixFromYawPitchRoll(cameraTargetPosition=position, distance=1.0,
                                                        yaw=-30.0, pitch=-30.0, roll=0.0, upAxisIndex=2)
        projection = client.computeProjectionMatrixFOV(fov=60.0, aspect=1.0, nearVal=0.1, farVal=100.0)
        _, _, pixels, _, _ = client.getCameraImage(RENDER_SIZE, RENDER_SIZE, viewMatrix=view,
                                                   projectionMatrix=projection,
                                                   renderer=pybullet.ER_TINY_RENDERER,
                                                   flags=pybullet.ER_NO_SEGMENTATION_MASK)
        return np.asarray(pixels, dtype=np.uint8).reshape(RENDER_SIZE, RENDER_SIZE, 4)[:, :, :3].copy()

    def close(self) -> None:
        if self._client is not None:
            self._client.disconnect()
            self._client = None
        super().close()
