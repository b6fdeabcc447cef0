"""The robot of the simulated experiments: the built-in Franka Panda carrying a parallel gripper,
standing at its base pose in a MuJoCo scene and executing joint trajectories.

The arm (:func:`demo2robot.arm.panda_mjcf`, Franka's DH table) is attached to a task scene with
MuJoCo's model editing (:class:`mujoco.MjSpec`): :func:`add_arm` edits a scene's spec,
:func:`arm_scene` does the same on MJCF text. It moves as an impedance-controlled arm does:

* **Joint position actuators with finite gains**, one per joint, with the force law
  ``tau = kp (q_ref - q) + kv (qd_ref - qd) + tau_ff`` (MuJoCo's position actuator,
  ``kp (ctrl - q) - kv qd``, its input led by ``(kv qd_ref + tau_ff) / kp``, see
  :class:`ArmCommands`). ``tau_ff`` is the torque the commanded motion needs by the arm's own
  model (inverse dynamics, :meth:`ArmHandles.inverse_dynamics`), as a computed-torque
  impedance controller adds it: the loops then only correct what the model does not know (a
  load, a contact, a mechanism), and their stiffness is the arm's compliance. The gains give
  every joint the same closed-loop bandwidth with critical damping,
  ``kp = M_ii w^2``, ``kv = 2 zeta M_ii w`` (``M_ii`` the joint's inertia at the rest posture,
  gripper and motor armature included; :func:`joint_gains`). The default, ``w = 20 rad/s``
  (3.2 Hz, a 0.05 s time constant), a few hertz of bandwidth as an impedance-controlled
  arm's (the PR2's): a motion that fights a mechanism pushes the arm off its path rather
  than tearing the handle out of the fingers; the TCP's stiffness is then of the order of a
  Cartesian impedance controller's (a few hundred to a few thousand N/m).
* **Gravity compensation** on every arm and gripper body (MuJoCo's ``gravcomp``), delivered
  through the joints' actuators (``actuatorgravcomp``): it counts against each joint's torque
  limit (``actuatorfrcrange``, Franka's 87 / 12 N m), as a real arm's does. What the arm
  carries (a grasped object, a handle) is not compensated: the position loops hold it.
* **Links** with Franka's published masses (its URDF's inertial parameters), their centres of
  mass and inertia from the link capsules; a reflected motor inertia (``armature``) of
  0.1 kg m^2 per joint, as in MuJoCo Menagerie's Panda.

The gripper is a body ``gripper`` at the TCP (``T_flange_tcp`` = the spec's ``tcp_in_flange``)
on the flange's link, the palm and two fingers as boxes of the spec's dimensions
(:meth:`GripperSpec.boxes`), the fingers on slide joints coupled by an equality, one force-
limited position actuator ``grip`` on the fixed tendon ``grip`` of their mean opening, friction
pads.

Names in the scene: everything of the arm carries :data:`ARM_PREFIX` (bodies ``arm_link0`` ..
``arm_link7``, joints and their actuators ``arm_joint1`` .., sites ``arm_flange`` and
``arm_tcp``, geoms ``arm_link1_column`` ..); the gripper's geoms start with
:data:`GRIPPER_PREFIX` (``gripper_palm``, ``gripper_finger_left``, ``gripper_finger_right``),
so that an executor tells a link's contact from the gripper's by the name.

Executing: :class:`ArmHandles` binds a compiled model (ids, gains; the TCP pose and the joint
positions from the state), :class:`JointSchedule` is a commanded joint trajectory (stamps,
joint vectors, gripper state per stamp: what ``generate --robot`` writes to ``joints.csv``),
interpolated by cubic splines between rests (smooth accelerations for the feed-forward) or
linearly, :func:`insert_dwells` stops it where the gripper closes or opens,
:meth:`ArmHandles.commands` turns it into per-step actuator inputs (:class:`ArmCommands`), so
that an executor's own loop sets them, steps and checks contacts;
:func:`run_joint_trajectory` is that loop at its simplest.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from demo2robot.arm.model import PANDA, Robot, panda_mjcf
from demo2robot.grasp.gripper import GripperSpec
from demo2robot.se3 import SE3
from demo2robot.sim import mujoco_adapter as mj

FloatArray = NDArray[np.float64]

#: the start of the names of everything of the arm in a scene (bodies, joints, geoms, ...)
ARM_PREFIX = "arm_"
#: the start of the names of the gripper's geoms (as in :mod:`demo2robot.sim.physics`)
GRIPPER_PREFIX = "gripper_"
#: the gripper's body (its frame is the TCP), finger joints, tendon and actuator
GRIPPER_BODY = "gripper"
FINGERS = ("finger_left", "finger_right")
FINGER_GEOMS = ("gripper_finger_left", "gripper_finger_right")
GRIP = "grip"
#: the keyframe :func:`add_arm` writes: the arm at ``q0``, its targets there, the gripper open
START_KEY = "arm_start"

#: Franka's link masses, link0 .. link7, kg (the inertial parameters of Franka's URDF,
#: ``franka_description``); the Franka hand is not mounted, the gripper below is
PANDA_LINK_MASSES = (0.630, 4.971, 0.647, 3.229, 3.588, 1.226, 1.667, 0.736)
#: joint torque limits, N m (Franka's "control parameters")
PANDA_TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: the closed gripper's command lies this far (m) past fully closed, so that the fingers
#: squeeze what they hold with their full force, as a force-limited gripper does
SQUEEZE = 0.03


@dataclass(frozen=True)
class ArmOptions:
    """How the arm is modelled and controlled (see the module's docstring for the reasons).

    Attributes
    ----------
    bandwidth_hz : float
        Closed-loop natural frequency of every joint's position loop at the rest posture, Hz;
        default ``20 / (2 pi)`` (20 rad/s).
    damping_ratio : float
        Of every joint's loop (1: critically damped).
    kp, kv : tuple of float, optional
        Explicit gains per joint (N m/rad, N m s/rad), overriding the bandwidth's.
    armature : float
        Reflected motor inertia per joint, kg m^2.
    joint_damping : float
        Viscous joint friction, N m s/rad (passive, besides ``kv``).
    gravity_compensation : bool
        Compensate the weight of the arm and the gripper (switch off to see the arm sag).
    link_masses : tuple of float or None
        Masses of ``link0`` .. ``link7``, kg; None keeps the capsules' density-based masses.
    torque_limits : tuple of float
        Per joint, N m: the most the actuator (its gravity compensation included) delivers.
    palm_mass, finger_mass : float
        Of the gripper's palm and of each finger, kg.
    grip_force : float
        Largest force of the grip actuator on the fingers' mean opening, N.
    grip_kp : float
        Its position gain, N/m.
    finger_friction : tuple of float
        The pads' sliding, torsional and rolling friction (condim 4).
    """

    bandwidth_hz: float = 20.0 / (2.0 * math.pi)
    damping_ratio: float = 1.0
    kp: tuple[float, ...] | None = None
    kv: tuple[float, ...] | None = None
    armature: float = 0.1
    joint_damping: float = 0.0
    gravity_compensation: bool = True
    link_masses: tuple[float, ...] | None = PANDA_LINK_MASSES
    torque_limits: tuple[float, ...] = PANDA_TORQUE_LIMITS
    palm_mass: float = 1.0
    finger_mass: float = 0.05
    grip_force: float = 40.0
    grip_kp: float = 1500.0
    finger_friction: tuple[float, float, float] = (1.5, 0.005, 0.0001)


def _check(robot: Robot, gripper: GripperSpec) -> None:
    if robot.source != PANDA:
        raise ValueError(f"only the built-in {PANDA!r} arm can be simulated, not {robot.source!r}")
    T = gripper.tcp_in_flange if gripper.tcp_in_flange is not None else SE3.identity()
    if not np.allclose(T.as_matrix(), robot.tcp_in_flange.as_matrix(), atol=1e-9):
        raise ValueError(
            f"the robot was loaded for another gripper than {gripper.name!r} (its tcp_in_flange "
            "differs); load it with this gripper"
        )


def _arm_spec(
    robot: Robot, gripper: GripperSpec, options: ArmOptions, kp: FloatArray, kv: FloatArray
) -> mujoco.MjSpec:
    """The arm alone (no gripper), its names not yet prefixed, with its actuators."""
    spec = mujoco.MjSpec.from_string(panda_mjcf(gripper, gripper_geoms=False))
    n = robot.n_joints
    if options.link_masses is not None:
        if len(options.link_masses) != n + 1:
            raise ValueError(f"link_masses needs {n + 1} masses, got {len(options.link_masses)}")
        plain = spec.compile()
        for i, mass in enumerate(options.link_masses):
            b = plain.body(f"link{i}")
            body = spec.body(f"link{i}")
            scale = mass / float(b.mass[0])
            body.explicitinertial = True
            body.mass = mass
            body.ipos = np.array(b.ipos)
            body.iquat = np.array(b.iquat)
            body.inertia = np.array(b.inertia) * scale
    limits = np.asarray(options.torque_limits, dtype=np.float64)
    if limits.shape != (n,):
        raise ValueError(f"torque_limits needs {n} values, got {limits.shape}")
    for i, name in enumerate(robot.joint_names):
        joint = spec.joint(name)
        joint.armature = options.armature
        joint.damping = [options.joint_damping, 0.0, 0.0]
        joint.actgravcomp = options.gravity_compensation
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = [-limits[i], limits[i]]
        actuator = spec.add_actuator()
        actuator.name = name
        actuator.target = name
        actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
        actuator.set_to_position(kp=float(kp[i]), kv=float(kv[i]))
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0 if options.gravity_compensation else 0.0
    return spec


def _box(body: mujoco.MjsBody, name: str, centre: FloatArray, half: FloatArray) -> mujoco.MjsGeom:
    geom = body.add_geom()
    geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_BOX
    geom.size = half
    geom.pos = centre
    geom.rgba = [0.25, 0.3, 0.4, 1.0]
    return geom


def _add_gripper(spec: mujoco.MjSpec, gripper: GripperSpec, options: ArmOptions) -> None:
    """The gripper on the attached arm's flange link, at its TCP site."""
    flange = spec.body(f"{ARM_PREFIX}link7")
    tcp = spec.site(f"{ARM_PREFIX}tcp")
    body = flange.add_body()
    body.name = GRIPPER_BODY
    body.pos = np.array(tcp.pos)  # the TCP in the flange link's frame (MuJoCo's own layout)
    body.quat = np.array(tcp.quat)
    body.gravcomp = 1.0 if options.gravity_compensation else 0.0
    centres, half = gripper.boxes()
    palm = _box(body, f"{GRIPPER_PREFIX}palm", centres[2], half[2])
    palm.mass = options.palm_mass
    o = gripper.max_opening / 2
    for side, name, centre, h in zip((-1.0, 1.0), FINGERS, centres[:2], half[:2], strict=True):
        finger = body.add_body()
        finger.name = name
        finger.gravcomp = body.gravcomp
        joint = finger.add_joint()
        joint.name = name
        joint.type = mujoco.mjtJoint.mjJNT_SLIDE
        joint.axis = [0.0, side, 0.0]  # towards the other finger
        joint.range = [0.0, o - 0.0005]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.damping = [300.0, 0.0, 0.0]
        joint.solref_limit = [0.002, 1.0]
        geom = _box(finger, f"{GRIPPER_PREFIX}{name}", centre, h)
        geom.mass = options.finger_mass
        geom.friction = list(options.finger_friction)
        geom.condim = 4
    tendon = spec.add_tendon()
    tendon.name = GRIP
    for name in FINGERS:
        tendon.wrap_joint(name, 0.5)
    equality = spec.add_equality()
    equality.type = mujoco.mjtEq.mjEQ_JOINT
    equality.objtype = mujoco.mjtObj.mjOBJ_JOINT
    equality.name1, equality.name2 = FINGERS
    equality.data[:5] = [0.0, 1.0, 0.0, 0.0, 0.0]
    equality.solref = [0.005, 1.0]
    # one actuator on the fingers' mean opening: it pushes both, the equality keeps them equal
    grip = spec.add_actuator()
    grip.name = GRIP
    grip.target = GRIP
    grip.trntype = mujoco.mjtTrn.mjTRN_TENDON
    grip.set_to_position(kp=options.grip_kp)
    grip.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    grip.forcerange = [-options.grip_force, options.grip_force]
    grip.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    grip.ctrlrange = [0.0, o + SQUEEZE]


def _build(
    spec: mujoco.MjSpec,
    robot: Robot,
    gripper: GripperSpec,
    options: ArmOptions,
    kp: FloatArray,
    kv: FloatArray,
) -> None:
    if spec.compiler.degree:
        raise ValueError('the scene must use radians (<compiler angle="radian"/>)')
    frame = spec.worldbody.add_frame()
    frame.pos = robot.base_pose.translation[0]
    frame.quat = mj.xyzw_to_wxyz(robot.base_pose.quat_xyzw[0])
    spec.attach(_arm_spec(robot, gripper, options, kp, kv), prefix=ARM_PREFIX, frame=frame)
    _add_gripper(spec, gripper, options)


def joint_gains(
    robot: Robot, gripper: GripperSpec, options: ArmOptions | None = None
) -> tuple[FloatArray, FloatArray]:
    """Each joint's position and velocity gain for the bandwidth of ``options``.

    ``kp_i = M_ii w^2`` and ``kv_i = 2 zeta M_ii w``, with ``M_ii`` the joint's diagonal entry
    of the joint-space inertia matrix at :attr:`Robot.rest` (the links, the gripper and the
    armature: the inertia the joint moves when the others stand still), ``w = 2 pi
    bandwidth_hz`` and ``zeta`` the damping ratio. Explicit ``options.kp`` / ``options.kv``
    are returned as they are.

    Returns
    -------
    kp : ndarray, shape (n,)
        N m/rad.
    kv : ndarray, shape (n,)
        N m s/rad.
    """
    options = options if options is not None else ArmOptions()
    _check(robot, gripper)
    n = robot.n_joints
    if options.kp is not None and options.kv is not None:
        kp, kv = np.asarray(options.kp, dtype=np.float64), np.asarray(options.kv, dtype=np.float64)
    else:
        spec = mujoco.MjSpec()
        spec.compiler.degree = False
        zeros = np.zeros(n)
        _build(spec, robot, gripper, options, zeros, zeros)
        model = spec.compile()
        data = mujoco.MjData(model)
        dofs = np.array([model.joint(ARM_PREFIX + j).dofadr[0] for j in robot.joint_names])
        qpos = np.array([model.joint(ARM_PREFIX + j).qposadr[0] for j in robot.joint_names])
        data.qpos[qpos] = robot.rest
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        inertia = np.diag(M)[dofs]
        w = 2.0 * math.pi * options.bandwidth_hz
        kp = inertia * w**2
        kv = 2.0 * options.damping_ratio * inertia * w
        if options.kp is not None:
            kp = np.asarray(options.kp, dtype=np.float64)
        if options.kv is not None:
            kv = np.asarray(options.kv, dtype=np.float64)
    if kp.shape != (n,) or kv.shape != (n,):
        raise ValueError(f"kp and kv need {n} gains each, got {kp.shape} and {kv.shape}")
    return kp, kv


def add_arm(
    spec: mujoco.MjSpec,
    robot: Robot,
    gripper: GripperSpec,
    q0: ArrayLike | None = None,
    options: ArmOptions | None = None,
) -> None:
    """Put the arm with its gripper into a scene, at :attr:`Robot.base_pose`.

    Parameters
    ----------
    spec : mujoco.MjSpec
        The scene, edited in place; its angles in radians. It must not yet hold names starting
        with :data:`ARM_PREFIX`, nor ``gripper``, ``finger_left``, ``finger_right``, ``grip``.
    robot : Robot
        The built-in ``panda`` (:func:`demo2robot.arm.load_robot`), loaded for ``gripper``.
    gripper : GripperSpec
        The mounted gripper; ``T_flange_tcp`` is its ``tcp_in_flange``.
    q0 : array-like, shape (n,), optional
        The arm's start, rad (default :attr:`Robot.rest`): the keyframe :data:`START_KEY`
        holds it (the rest of the scene at its ``qpos0``), the arm's targets there and the
        gripper open. The scene's own keyframes, if any, are not completed for the arm.
    options : ArmOptions, optional

    Raises
    ------
    ValueError
        For an arm other than the built-in panda, a robot loaded for another gripper, a scene
        in degrees, or a ``q0`` of the wrong shape.
    """
    options = options if options is not None else ArmOptions()
    q_start = np.asarray(robot.rest if q0 is None else q0, dtype=np.float64)
    if q_start.shape != (robot.n_joints,):
        raise ValueError(f"q0 must have shape ({robot.n_joints},), got {q_start.shape}")
    kp, kv = joint_gains(robot, gripper, options)
    _build(spec, robot, gripper, options, kp, kv)
    model = spec.compile()
    handles = ArmHandles(model, robot)
    qpos = np.array(model.qpos0)
    qpos[handles.qpos_indices] = q_start
    ctrl = np.zeros(model.nu)
    ctrl[handles.actuators] = q_start
    key = spec.add_key()
    key.name = START_KEY
    key.qpos = qpos
    key.ctrl = ctrl


def arm_scene(
    scene_xml: str,
    robot: Robot,
    gripper: GripperSpec,
    q0: ArrayLike | None = None,
    options: ArmOptions | None = None,
) -> str:
    """:func:`add_arm` on an MJCF document: the scene with the arm, as MJCF text.

    MuJoCo writes the document again (numbers to 6 significant digits: link poses move by
    about 1e-7 m).
    """
    spec = mujoco.MjSpec.from_string(scene_xml)
    add_arm(spec, robot, gripper, q0, options)
    return str(spec.to_xml())


class ArmHandles:
    """The arm in a compiled scene: its ids, its gains, and the state read back.

    Parameters
    ----------
    model : mujoco.MjModel
        A scene made by :func:`add_arm` or :func:`arm_scene`.
    robot : Robot
        The robot it was made for (its joint names; its base pose is in the scene already).

    Attributes
    ----------
    joint_names : tuple of str, length n
        The arm's joints in the scene (:data:`ARM_PREFIX` + the robot's names).
    qpos_indices, dof_indices : ndarray of int, shape (n,)
        Their addresses in ``qpos`` and ``qvel``.
    actuators : ndarray of int, shape (n,)
        The joints' position actuators.
    grip : int
        The gripper's actuator.
    kp, kv : ndarray, shape (n,)
        The actuators' gains, N m/rad and N m s/rad, read from the model.
    grip_open, grip_closed : float
        The grip actuator's inputs that open and close the gripper, m.
    tcp_site : int
        The TCP site on the flange link.
    arm_geoms, gripper_geoms, finger_geoms : ndarray of bool, shape (ngeom,)
        Which geoms are the arm's links', the gripper's, the two fingers'.
    """

    def __init__(self, model: mujoco.MjModel, robot: Robot) -> None:
        self.model = model
        self.joint_names = tuple(ARM_PREFIX + name for name in robot.joint_names)
        joints = [model.joint(name) for name in self.joint_names]
        self.qpos_indices = np.array([j.qposadr[0] for j in joints], dtype=np.intp)
        self.dof_indices = np.array([j.dofadr[0] for j in joints], dtype=np.intp)
        self.actuators = np.array(
            [model.actuator(name).id for name in self.joint_names], dtype=np.intp
        )
        self.grip = int(model.actuator(GRIP).id)
        self.kp = np.array(model.actuator_gainprm[self.actuators, 0], dtype=np.float64)
        self.kv = -np.array(model.actuator_biasprm[self.actuators, 2], dtype=np.float64)
        self.grip_open, self.grip_closed = (float(v) for v in model.actuator_ctrlrange[self.grip])
        self.tcp_site = int(model.site(ARM_PREFIX + "tcp").id)
        names = mj.geom_names(model)
        self.arm_geoms = np.array([n.startswith(ARM_PREFIX) for n in names])
        self.gripper_geoms = np.array([n.startswith(GRIPPER_PREFIX) for n in names])
        self.finger_geoms = np.array([n in FINGER_GEOMS for n in names])

    @property
    def n_joints(self) -> int:
        """Number of arm joints, n."""
        return len(self.joint_names)

    def joint_positions(self, data: mujoco.MjData) -> FloatArray:
        """The arm's joint angles, rad, shape (n,), a copy."""
        return np.array(data.qpos[self.qpos_indices], dtype=np.float64)

    def joint_velocities(self, data: mujoco.MjData) -> FloatArray:
        """The arm's joint speeds, rad/s, shape (n,), a copy."""
        return np.array(data.qvel[self.dof_indices], dtype=np.float64)

    def tcp_pose(self, data: mujoco.MjData) -> SE3:
        """``T_world_tcp`` from the state (after a step or ``mj_forward``), length 1."""
        return mj.site_pose(data, self.tcp_site)

    def tcp_position(self, data: mujoco.MjData) -> FloatArray:
        """The TCP's position in the world, m, shape (3,), a copy."""
        return np.array(data.site_xpos[self.tcp_site], dtype=np.float64)

    def set_targets(self, data: mujoco.MjData, q: ArrayLike, qd: ArrayLike | None = None) -> None:
        """Command joint positions ``q`` (rad, shape (n,)) and, optionally, velocities ``qd``
        (rad/s): the actuator inputs are ``q + kv / kp qd``."""
        ctrl = np.asarray(q, dtype=np.float64)
        if qd is not None:
            ctrl = ctrl + self.kv / self.kp * np.asarray(qd, dtype=np.float64)
        data.ctrl[self.actuators] = ctrl

    def set_grip(self, data: mujoco.MjData, closed: bool) -> None:
        """Command the gripper closed (squeezing with its full force) or open."""
        data.ctrl[self.grip] = self.grip_closed if closed else self.grip_open

    def reset(self, data: mujoco.MjData, q: ArrayLike | None = None, closed: bool = False) -> None:
        """Reset the simulation to the keyframe :data:`START_KEY` (or the model's defaults if it
        has none), then put the arm at rest at ``q`` (rad, shape (n,); default the keyframe's)
        with its targets there, and the gripper's command; ``mj_forward`` is run."""
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, START_KEY)
        if key >= 0:
            mujoco.mj_resetDataKeyframe(self.model, data, key)
        else:
            mujoco.mj_resetData(self.model, data)
        if q is not None:
            data.qpos[self.qpos_indices] = np.asarray(q, dtype=np.float64)
        self.set_targets(data, self.joint_positions(data))
        self.set_grip(data, closed)
        mujoco.mj_forward(self.model, data)

    def commands(
        self, schedule: JointSchedule, times: ArrayLike, feedforward: bool = True
    ) -> ArmCommands:
        """The actuator inputs at each of ``times`` (s, shape (k,)) for ``schedule``.

        With ``feedforward`` the position loops get the torque the commanded motion needs
        (:attr:`ArmCommands.torque`), so that they only correct what the model does not know
        (a load, a contact, a mechanism): their stiffness, the arm's compliance, stays as it is.
        """
        if schedule.joints.shape[1] != self.n_joints:
            raise ValueError(
                f"the schedule has {schedule.joints.shape[1]} joints, the arm {self.n_joints}"
            )
        t = np.asarray(times, dtype=np.float64)
        q, qd, qdd, closed = schedule.at(t)
        torque = np.zeros_like(q)
        moving = np.any((qd != 0) | (qdd != 0), axis=1)  # at rest the torque is nought
        if feedforward and moving.any():
            torque[moving] = self.inverse_dynamics(q[moving], qd[moving], qdd[moving])
        ctrl = q + (qd * self.kv + torque) / self.kp
        grip = np.where(closed, self.grip_closed, self.grip_open)
        return ArmCommands(self.actuators, self.grip, t, q, qd, qdd, closed, torque, ctrl, grip)

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> FloatArray:
        """``M(q) qdd + C(q, qd) qd`` of the arm (links, armature, the gripper with its fingers
        at rest; nothing it touches), gravity aside: the torques of a motion, N m.

        Parameters
        ----------
        q, qd, qdd : array-like, shape (k, n)
            rad, rad/s, rad/s^2.

        Returns
        -------
        ndarray, shape (k, n)
        """
        Q, V, A = (np.atleast_2d(np.asarray(x, dtype=np.float64)) for x in (q, qd, qdd))
        model = self.model
        scratch = mujoco.MjData(model)
        armature = np.asarray(model.dof_armature[self.dof_indices], dtype=np.float64)
        full, weight = np.zeros(model.nv), np.zeros(model.nv)
        out = np.empty_like(Q)
        for k in range(len(Q)):
            scratch.qpos[self.qpos_indices] = Q[k]
            mujoco.mj_kinematics(model, scratch)
            mujoco.mj_comPos(model, scratch)
            scratch.qvel[self.dof_indices] = 0.0
            mujoco.mj_comVel(model, scratch)
            mujoco.mj_rne(model, scratch, 0, weight)  # gravity alone
            scratch.qvel[self.dof_indices] = V[k]
            scratch.qacc[self.dof_indices] = A[k]
            mujoco.mj_comVel(model, scratch)
            mujoco.mj_rne(model, scratch, 1, full)
            out[k] = full[self.dof_indices] - weight[self.dof_indices]
        return out + armature * A  # RNE leaves out the motors' (reflected) inertia


#: the interpolations of a :class:`JointSchedule`
INTERPOLATIONS = ("cubic", "linear")


@dataclass(frozen=True)
class JointSchedule:
    """A commanded joint trajectory between its stamps.

    The arm stands still where two consecutive stamps hold the same joints (a dwell) and before
    the first and after the last stamp. Between such rests it moves along a cubic spline
    through the stamps' joints with zero speed at the rests (``"cubic"``, the default: smooth
    accelerations, for the feed-forward of :meth:`ArmHandles.commands`), or at the constant
    speed of each segment (``"linear"``). The gripper state of a stamp holds until the next.

    Attributes
    ----------
    times : ndarray, shape (m,)
        Non-decreasing, s, in the simulation's time (a file's stamps less its first stamp);
        equal times only with equal joints.
    joints : ndarray, shape (m, n)
        rad.
    closed : ndarray of bool, shape (m,)
        Whether the gripper is commanded closed from each stamp on.
    interpolation : str
        ``"cubic"`` or ``"linear"``.
    """

    times: FloatArray
    joints: FloatArray
    closed: NDArray[np.bool_]
    interpolation: str = "cubic"

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=np.float64).reshape(-1)
        q = np.asarray(self.joints, dtype=np.float64)
        c = np.asarray(self.closed, dtype=bool).reshape(-1)
        if q.ndim != 2 or q.shape[0] != len(t) or len(c) != len(t) or len(t) == 0:
            raise ValueError(
                f"need times (m,), joints (m, n), closed (m,) with m >= 1, got {t.shape}, "
                f"{q.shape}, {c.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise ValueError("times and joints must be finite")
        if np.any(np.diff(t) < 0):
            raise ValueError("times must not decrease")
        still = np.all(q[1:] == q[:-1], axis=1)
        jump = np.flatnonzero((np.diff(t) == 0) & ~still)
        if len(jump):
            raise ValueError(f"the joints jump at t = {t[jump[0]]!r} s (two stamps, one time)")
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {INTERPOLATIONS}")
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "joints", q)
        object.__setattr__(self, "closed", c)

    @classmethod
    def from_stamps(
        cls, stamps: ArrayLike, joints: ArrayLike, closed: ArrayLike, interpolation: str = "cubic"
    ) -> JointSchedule:
        """From a file's stamps (s, shape (m,), e.g. UNIX time): the first stamp is time 0."""
        t = np.asarray(stamps, dtype=np.float64).reshape(-1)
        return cls(
            t - (t[0] if len(t) else 0.0), np.asarray(joints), np.asarray(closed), interpolation
        )

    @property
    def duration(self) -> float:
        """The last stamp's time, s."""
        return float(self.times[-1])

    def _moves(self) -> list[tuple[int, int]]:
        """The stamps ``(a, b)`` of each motion between two rests."""
        q = self.joints
        still = np.all(q[1:] == q[:-1], axis=1)
        rests = {0, len(q) - 1}
        for i in np.flatnonzero(still).tolist():
            rests.update((i, i + 1))
        ends = sorted(rests)
        return [(a, b) for a, b in itertools.pairwise(ends) if not (b == a + 1 and still[a])]

    def at(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
        """The commanded joints, speeds, accelerations and gripper state at times ``t``.

        Parameters
        ----------
        t : array-like, shape (k,)
            s.

        Returns
        -------
        q : ndarray, shape (k, n)
            rad.
        qd : ndarray, shape (k, n)
            rad/s.
        qdd : ndarray, shape (k, n)
            rad/s^2 (zero for ``"linear"``).
        closed : ndarray of bool, shape (k,)
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        times, joints = self.times, self.joints
        last = np.searchsorted(times, t, side="right") - 1  # the stamp at or before t
        closed = self.closed[np.clip(last, 0, len(times) - 1)]
        q = joints[np.clip(last, 0, len(times) - 1)].copy()  # at rest unless moving below
        qd = np.zeros_like(q)
        qdd = np.zeros_like(q)
        for a, b in self._moves():
            inside = (t >= times[a]) & (t < times[b])
            if not inside.any():
                continue
            x = t[inside]
            if self.interpolation == "cubic":
                spline = CubicSpline(times[a : b + 1], joints[a : b + 1], bc_type="clamped")
                q[inside], qd[inside], qdd[inside] = spline(x), spline(x, 1), spline(x, 2)
            else:
                i = np.clip(np.searchsorted(times, x, side="right") - 1, a, b - 1)
                step = (joints[i + 1] - joints[i]) / (times[i + 1] - times[i])[:, None]
                q[inside] = joints[i] + (x - times[i])[:, None] * step
                qd[inside] = step
        return q, qd, qdd, closed


@dataclass(frozen=True, eq=False)
class ArmCommands:
    """The arm's and the gripper's actuator inputs for a run of physics steps, computed at once
    (:meth:`ArmHandles.commands`); ``apply(data, k)`` sets step ``k``'s.

    Attributes
    ----------
    actuators : ndarray of int, shape (n,)
    grip_actuator : int
    times : ndarray, shape (k,)
        Time of each step, s.
    q, qd, qdd : ndarray, shape (k, n)
        The commanded joints (rad), speeds (rad/s) and accelerations (rad/s^2).
    closed : ndarray of bool, shape (k,)
    torque : ndarray, shape (k, n)
        The feed-forward torque, N m: the arm's (and the empty gripper's) own inverse dynamics
        along the commanded motion, ``M(q) qdd + C(q, qd) qd``, gravity aside (compensated).
    ctrl : ndarray, shape (k, n)
        The position actuators' inputs, ``q + (kv qd + torque) / kp``: with MuJoCo's position
        actuator ``kp (ctrl - q) - kv qd`` this is ``kp (q_ref - q) + kv (qd_ref - qd) +
        torque``.
    grip : ndarray, shape (k,)
        The grip actuator's input, m.
    """

    actuators: NDArray[np.intp]
    grip_actuator: int
    times: FloatArray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray
    closed: NDArray[np.bool_]
    torque: FloatArray
    ctrl: FloatArray
    grip: FloatArray

    def __len__(self) -> int:
        return len(self.times)

    def apply(self, data: mujoco.MjData, k: int) -> None:
        """Set the actuator inputs of step ``k``."""
        data.ctrl[self.actuators] = self.ctrl[k]
        data.ctrl[self.grip_actuator] = self.grip[k]


@dataclass(frozen=True, eq=False)
class ArmRun:
    """What :func:`run_joint_trajectory` recorded, one row per physics step (after it).

    Attributes
    ----------
    times : ndarray, shape (k,)
        s, the step's end.
    q : ndarray, shape (k, n)
        The arm's joints, rad.
    tcp : SE3, length k
        ``T_world_tcp``.
    commands : ArmCommands
        What was commanded at each step (at its start).
    """

    times: FloatArray
    q: FloatArray
    tcp: SE3
    commands: ArmCommands = field(repr=False)


def insert_dwells(schedule: JointSchedule, dwell: float) -> JointSchedule:
    """The schedule held still for ``dwell`` seconds wherever the gripper closes or opens (at
    the last stamp before the change, with the new state), later stamps shifted by the dwells
    before them: the robot stops to grasp and to release."""
    t, q, c = schedule.times, schedule.joints, schedule.closed
    times: list[float] = []
    index: list[int] = []
    states: list[bool] = []
    shift = 0.0
    for i in range(len(t)):
        if i and c[i] != c[i - 1]:
            for extra in (0.0, dwell):
                times.append(t[i - 1] + shift + extra)
                index.append(i - 1)
                states.append(bool(c[i]))
            shift += dwell
        times.append(t[i] + shift)
        index.append(i)
        states.append(bool(c[i]))
    return JointSchedule(
        np.asarray(times), q[np.asarray(index)], np.asarray(states), schedule.interpolation
    )


def run_joint_trajectory(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    handles: ArmHandles,
    schedule: JointSchedule,
    settle: float = 0.0,
    observe: Callable[[int, mujoco.MjModel, mujoco.MjData], None] | None = None,
    feedforward: bool = True,
) -> ArmRun:
    """Execute a joint trajectory from the current state: at every physics step set the
    commands of :meth:`ArmHandles.commands` (with its ``feedforward``) and step; ``settle``
    seconds more holding the end.

    The run starts where ``data`` is (e.g. after :meth:`ArmHandles.reset` at the schedule's
    first joints) at time 0 of the schedule. ``observe(k, model, data)`` is called after each
    step ``k`` (e.g. to check contacts).

    Returns
    -------
    ArmRun
    """
    dt = float(model.opt.timestep)
    steps = int(np.ceil((schedule.duration + settle) / dt - 1e-9))
    commands = handles.commands(schedule, np.arange(steps) * dt, feedforward)
    q = np.empty((steps, handles.n_joints))
    R = np.empty((steps, 3, 3))
    p = np.empty((steps, 3))
    for k in range(steps):
        commands.apply(data, k)
        mujoco.mj_step(model, data)
        q[k] = data.qpos[handles.qpos_indices]
        p[k] = data.site_xpos[handles.tcp_site]
        R[k] = data.site_xmat[handles.tcp_site].reshape(3, 3)
        if observe is not None:
            observe(k, model, data)
    return ArmRun((np.arange(steps, dtype=np.float64) + 1.0) * dt, q, SE3(R, p), commands)
