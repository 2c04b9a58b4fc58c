"""The plant: a thin MuJoCo wrapper.  The only module that imports mujoco.

MuJoCo's names (qpos, qvel, ctrl, qfrc_applied) stay in here; outside it the
arm has q, qd and tau.  Torque motors drive the arm's joints (the driven ones);
a model may have more joints, which no motor drives (the undriven ones, such as
a gripper's fingers): MuJoCo simulates them as the model says, and q, qd and tau
are the driven joints' only.

``Dynamics`` is the cloud's own copy of a model (its own mjModel and mjData, never
the plant's), handed to the cloud as the addresses and arrays its kernels need
(cloud_node.model), so that the cloud never imports mujoco.
"""

from __future__ import annotations

import ctypes
import glob
import os
from pathlib import Path

import mujoco
import numpy as np

from robot_node.environment import sine_force

INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}
ONE_DOF = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))  # the joints a motor may drive


def c_library() -> str:
    """Path of the MuJoCo library the binding loaded, for a compiled caller; RuntimeError where there is none.

    Looked for beside the binding (the PyPI wheels' layout), the binding's own version first should
    another lie there; a binding without ``_address`` on its structs cannot hand their addresses out.
    """
    found = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco*")),
                   key=lambda path: mujoco.__version__ not in os.path.basename(path))
    if not found or not hasattr(mujoco.MjModel, "_address"):
        raise RuntimeError(f"mujoco {mujoco.__version__}: no libmujoco beside the binding, or no _address")
    # The binding links this same library, so dlopen hands back the copy it already loaded.
    return found[0]


class GravityCompensationError(ValueError):
    """A model the robot's own gravity compensation cannot be added to."""


class UnknownBody(ValueError):
    """A mass scale for a body the model does not have."""


def load_model(model_path: str | Path | None = None, *, xml: str | None = None,
               gravity_compensation: bool = False) -> mujoco.MjModel:
    """The MJCF compiled; ValueError when it does not parse or compile.

    ``gravity_compensation``: the robot adds its own gravity torque to the commanded one before the clamp, as
    Franka's torque interface does.  That is MuJoCo's own gravity compensation routed through the actuators:
    every body's ``gravcomp`` = 1 and every joint's ``actuatorgravcomp``, so that MuJoCo adds the gravity torque
    (``qfrc_gravcomp``, the gravity part of ``qfrc_bias``) to ``qfrc_actuator`` and then clamps the sum to the
    joint's ``actuatorfrcrange`` (``compensate_gravity`` then keeps it to the arm and moves the torque limits
    there).
    """
    if not gravity_compensation:
        return mujoco.MjModel.from_xml_string(xml) if xml is not None else mujoco.MjModel.from_xml_path(str(model_path))
    spec = mujoco.MjSpec.from_string(xml) if xml is not None else mujoco.MjSpec.from_file(str(model_path))
    for body in spec.bodies:
        if body.name != "world":
            if body.gravcomp:
                raise GravityCompensationError(f"body {body.name!r} has its own gravcomp ({body.gravcomp:g}): with "
                                 f"robot.gravity_compensation the robot compensates every body's weight")
            body.gravcomp = 1.0
    for joint in spec.joints:
        joint.actgravcomp = True
    return spec.compile()


def torque_motors(m: mujoco.MjModel) -> int:
    """The number of driven joints; ValueError, naming the actuator, unless every actuator is a plain torque motor
    on a joint (gear 1, gain 1, no bias, no activation) and actuator i drives joint i (the driven joints first)."""
    if m.nu == 0:
        raise ValueError("the model has no actuators: the plant needs a torque motor on each driven joint "
                         '(<motor joint="..." gear="1" ctrlrange="..."/>)')
    for i in range(m.nu):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"#{i}"
        why = None
        if m.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
            why = f"it acts on a {mujoco.mjtTrn(m.actuator_trntype[i]).name[6:].lower()}, not a joint"
        elif int(m.jnt_type[m.actuator_trnid[i, 0]]) not in ONE_DOF:
            why = "its joint is not a hinge or a slide"
        elif m.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_NONE:
            why = f"it has activation dynamics (dyntype {mujoco.mjtDyn(m.actuator_dyntype[i]).name[6:].lower()})"
        elif m.actuator_biastype[i] != mujoco.mjtBias.mjBIAS_NONE:
            why = (f"it has a bias (biastype {mujoco.mjtBias(m.actuator_biastype[i]).name[7:].lower()}): "
                   "a position or velocity servo")
        elif m.actuator_gaintype[i] != mujoco.mjtGain.mjGAIN_FIXED or m.actuator_gainprm[i, 0] != 1 \
                or m.actuator_gainprm[i, 1:].any():
            why = "its gain is not a fixed 1 (gaintype, gainprm)"
        elif m.actuator_gear[i, 0] != 1 or m.actuator_gear[i, 1:].any():
            why = f"its gear is {m.actuator_gear[i].tolist()}, not 1 (the torque commanded is the joint's)"
        elif m.actuator_plugin[i] >= 0:
            why = "it is a plugin"
        if why:
            raise ValueError(f"actuator {name!r} is not a torque motor on a joint: {why}")
        j = int(m.actuator_trnid[i, 0])
        if j != i or m.jnt_qposadr[j] != i or m.jnt_dofadr[j] != i:
            joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}"
            raise ValueError(f"actuator {name!r} (#{i}) drives joint {joint!r} (#{j}): the plant needs the driven "
                             "joints first, in the actuators' order (actuator i on joint i), the undriven after them")
    return m.nu


def torque_limits(m: mujoco.MjModel, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each driven joint's torque limits: its motor's ctrlrange, within its forcerange and its joint's
    actuatorfrcrange where those are limited (-inf, inf where none is)."""
    low, high = np.full(n, -np.inf), np.full(n, np.inf)
    for limited, rng in ((m.actuator_ctrllimited, m.actuator_ctrlrange), (m.actuator_forcelimited,
                                                                          m.actuator_forcerange),
                         (m.jnt_actfrclimited[:n], m.jnt_actfrcrange[:n])):
        on = np.asarray(limited[:n], bool)
        low = np.where(on, np.maximum(low, rng[:n, 0]), low)
        high = np.where(on, np.minimum(high, rng[:n, 1]), high)
    return low, high


def compensate_gravity(m: mujoco.MjModel, n: int, low: np.ndarray, high: np.ndarray) -> None:
    """The robot's own gravity compensation, on a model ``load_model`` compiled with it: the arm's bodies (those
    a driven joint carries) compensated, nothing else; the limits moved from ctrl and the motors' force to each
    driven joint's total actuator force (its motor's torque plus the gravity torque MuJoCo adds there); an
    undriven joint of the arm limited to 0, so that nothing is added to a joint no motor drives.
    GravityCompensationError for an undriven ball or free joint on the arm (MuJoCo limits its first DOF only)."""
    in_arm = np.zeros(m.nbody, bool)
    in_arm[m.jnt_bodyid[:n]] = True
    for b in range(1, m.nbody):  # a parent's id is below its children's
        in_arm[b] |= in_arm[m.body_parentid[b]]
    m.body_gravcomp[~in_arm] = 0.0
    for j in range(n, m.njnt):
        if not in_arm[m.jnt_bodyid[j]]:
            m.jnt_actgravcomp[j] = 0
        elif int(m.jnt_type[j]) not in ONE_DOF:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}"
            raise GravityCompensationError(f"the undriven joint {name!r} on the arm is a ball or free joint: "
                                           "MuJoCo's compensation through the actuators cannot leave it out")
        else:
            m.jnt_actfrclimited[j] = 1
            m.jnt_actfrcrange[j] = 0.0
    m.actuator_ctrllimited[:] = 0
    m.actuator_forcelimited[:] = 0
    finite = np.isfinite(low) & np.isfinite(high)
    m.jnt_actfrclimited[:n] = finite
    m.jnt_actfrcrange[:n] = np.where(finite[:, None], np.stack([low, high], axis=1), 0.0)


class Plant:
    """Apply torque, apply the environment force (robot_node.environment), step, read q and qd.

    q, qd and tau are the driven joints' (actuator i drives joint i, for i < dof); ``undriven_joints`` names the
    others, which MuJoCo simulates as the model says.  ``gravity_compensation``: the robot adds its own gravity
    torque to tau before the clamp (``load_model``); the clamp is then MuJoCo's, on each joint's total actuator
    force, and ``tau_low``, ``tau_high`` (the robot's own clamp of tau) are unlimited.  ValueError for a model
    that does not parse, or has other actuators than torque motors on joints (``torque_motors``).
    """

    def __init__(self, model_path: str | Path | None = None, *, xml: str | None = None, dt: float = 0.001,
                 integrator: str = "euler", env_damping: float = 0.0, env_sine: float = 0.0,
                 gravity_compensation: bool = False):
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator: expected one of {sorted(INTEGRATORS)}, got {integrator!r}")
        self.model = load_model(model_path, xml=xml, gravity_compensation=gravity_compensation)
        m = self.model
        n = torque_motors(m)
        self.model.opt.timestep = dt
        self.model.opt.integrator = INTEGRATORS[integrator]
        self.data = mujoco.MjData(self.model)
        self.dof = n
        self.dt = dt
        self.gravity_compensation = bool(gravity_compensation)
        self.env_damping = float(env_damping)
        self.env_sine = float(env_sine)
        m.dof_damping[:n] += self.env_damping
        # The limits of the torque each driven joint receives (tau, or tau + g(q) with gravity compensation) [N m].
        self.torque_low, self.torque_high = torque_limits(m, n)
        unlimited = np.flatnonzero(~(np.isfinite(self.torque_low) & np.isfinite(self.torque_high)))
        if len(unlimited):  # the robot's clamp, and its safe action's, need a bound on every joint's torque
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, int(unlimited[0])) or f"#{unlimited[0]}"
            raise ValueError(f"actuator {name!r} has no finite torque limit: give it a ctrlrange (or a forcerange, "
                             'or its joint an actuatorfrcrange), e.g. ctrlrange="-10 10"')
        if self.gravity_compensation:
            compensate_gravity(m, n, self.torque_low, self.torque_high)
            self.tau_low, self.tau_high = np.full(n, -np.inf), np.full(n, np.inf)
        else:
            self.tau_low, self.tau_high = self.torque_low, self.torque_high
        self._views()
        self._scratch = mujoco.MjData(self.model)
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt)]
        self.joint_names = names[:n]
        self.undriven_joints = names[n:]

    def _views(self) -> None:
        """Cache the MjData array views: each attribute access builds a new numpy view (~0.2 us)."""
        d, n = self.data, self.dof
        self._qpos, self._qvel, self._ctrl, self._qfrc = d.qpos[:n], d.qvel[:n], d.ctrl, d.qfrc_applied[:n]
        self._gravity = d.qfrc_gravcomp[:n]

    def reset(self, q0=None, qd0=None) -> None:
        """Every joint at the model's reference (qpos0) at rest, then the driven joints at q0, qd0."""
        mujoco.mj_resetData(self.model, self.data)
        if q0 is not None:
            self._qpos[:] = q0
        if qd0 is not None:
            self._qvel[:] = qd0
        mujoco.mj_forward(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        return self._qpos

    @property
    def qd(self) -> np.ndarray:
        return self._qvel

    @property
    def tau_input(self) -> np.ndarray:
        """The actuator input buffer itself: a torque clamped into it is applied by ``step`` without a copy."""
        return self._ctrl

    @property
    def gravity_applied(self) -> np.ndarray:
        """The gravity torque MuJoCo added to the driven joints' actuator force in the last step (qfrc_gravcomp,
        computed at the state the step started from); zero without gravity compensation."""
        return self._gravity

    def step(self, tau: np.ndarray) -> None:
        """One physics step of dt with the torque ``tau`` (already clamped by the caller)."""
        if tau is not self._ctrl:
            self._ctrl[...] = tau
        if self.env_sine:
            sine_force(self._qpos, self.env_sine, self._qfrc)
        mujoco.mj_step(self.model, self.data)

    def c_entry(self, function: str = "mj_step", *, scratch: bool = False) -> tuple[int, int, int]:
        """Addresses of MuJoCo's C ``function`` (one taking ``(const mjModel*, mjData*)``: mj_step,
        mj_kinematics) and of this plant's mjModel and mjData (its scratch copy with ``scratch``).

        For the compiled loop (delaylab.runners.rollout), which steps this same model and data with no Python
        call per step and applies the environment force itself, as ``step`` does.  RuntimeError where
        ``c_library`` does.
        """
        fn = ctypes.cast(getattr(ctypes.CDLL(c_library()), function), ctypes.c_void_p).value
        data = self._scratch if scratch else self.data
        return int(fn), int(self.model._address), int(data._address)

    def chain_layout(self) -> tuple[np.ndarray, int]:
        """(body id of each driven joint, the last site's id or -1): what ``chain_points`` draws."""
        m = self.model
        return np.array([int(m.jnt_bodyid[j]) for j in range(self.dof)]), m.nsite - 1

    def scratch_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The scratch copy's (q, body positions, site positions) arrays, for a compiled ``chain_points``."""
        s = self._scratch
        return s.qpos[:self.dof], s.xpos, s.site_xpos

    def inertia(self, q) -> np.ndarray:
        """MuJoCo's M(q) of the driven joints (mj_fullM), evaluated on a scratch copy (the undriven at qpos0)."""
        s, n = self._scratch, self.dof
        s.qpos[:n] = q
        mujoco.mj_forward(self.model, s)
        out = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, s, out)
        return out[:n, :n].copy() if n < self.model.nv else out

    def bias_force(self, q, qd) -> np.ndarray:
        """MuJoCo's C(q, qd) qd + g(q) (qfrc_bias) on the driven joints, on a scratch copy (the undriven at qpos0,
        at rest)."""
        s, n = self._scratch, self.dof
        s.qpos[:n] = q
        s.qvel[:n] = qd
        mujoco.mj_forward(self.model, s)
        return s.qfrc_bias[:n].copy()

    def chain_points(self, q_batch: np.ndarray) -> np.ndarray:
        """World positions of each driven joint's body origin and of the last site (the tip), per row of q:
        (N, dof+1, 3).

        For drawing the true, predicted and delayed arms in the recording.
        """
        q_batch = np.atleast_2d(np.asarray(q_batch, dtype=np.float64))
        s = self._scratch
        m = self.model
        bodies, site = self.chain_layout()
        out = np.full((len(q_batch), len(bodies) + 1, 3), np.nan)
        finite = np.flatnonzero(np.isfinite(q_batch).all(axis=1))
        qpos, xpos, kinematics = s.qpos, s.xpos, mujoco.mj_kinematics
        tip = s.site_xpos[site] if site >= 0 else None
        n = self.dof
        for i in finite.tolist():
            qpos[:n] = q_batch[i]
            kinematics(m, s)
            row = out[i]
            row[:-1] = xpos[bodies]
            row[-1] = tip if tip is not None else xpos[bodies[-1]]
        return out


def locked_model(model_path: str | Path | None, xml: str | None, m: mujoco.MjModel, n: int) -> mujoco.MjModel:
    """The model with its undriven joints (index >= n) locked at their reference: removed, so that their bodies
    are rigidly attached where qpos0 puts them, with the equality constraints on them, the keyframes and the
    sensors (which would name them or their sizes)."""
    spec = mujoco.MjSpec.from_string(xml) if xml is not None else mujoco.MjSpec.from_file(str(model_path))
    joints = list(spec.joints)
    undriven = {joints[j].name for j in range(n, m.njnt)} - {""}
    for e in list(spec.equalities):
        if e.type == mujoco.mjtEq.mjEQ_JOINT and {e.name1, e.name2} & undriven:
            spec.delete(e)
    for element in [*spec.keys, *spec.sensors, *joints[n:]]:
        spec.delete(element)
    return spec.compile()


class Dynamics:
    """The cloud's own MuJoCo copy of an arm (cloud_node.model's MUJOCO kind): its own mjModel and mjData, loaded
    from the MJCF, never the plant's.  The cloud's kernels set q, qd and the torque (qfrc_applied) or the
    acceleration (qacc) in ``qpos``, ``qvel``, ``qfrc_applied``, ``qacc`` and call MuJoCo's C ``mj_forward``
    (reading ``qacc``) or ``mj_inverse`` (reading ``qfrc_inverse``) through the addresses in ``entry``.

    The copy is the driven arm: the undriven joints are locked at the model's reference (``locked_model``: the
    Panda's fingers closed, a rigid hand), so its nv is ``dof`` and its forward and inverse dynamics are each
    other's inverse.  It keeps what the MJCF says of the driven joints (damping, armature, limits); the plant's
    environment force is not in it (the cloud does not know it).

    ``mass_scale``, ``body_mass_scale`` (body name -> factor, on top of it): a mismatched model, each body's mass
    and inertia tensor scaled (its centre of mass kept).  ``gravity=False``: no gravity, for a robot that
    compensates its own (the cloud then commands the task torque).  ``entry`` and the arrays are valid as long as
    this object lives: whatever holds the kernel model holds this.  ValueError as for the plant, UnknownBody;
    RuntimeError where ``c_library`` does.
    """

    def __init__(self, model_path: str | Path | None = None, *, xml: str | None = None, mass_scale: float = 1.0,
                 body_mass_scale: dict[str, float] | None = None, gravity: bool = True):
        m = load_model(model_path, xml=xml)
        self.dof = torque_motors(m)
        if m.njnt > self.dof:
            m = locked_model(model_path, xml, m, self.dof)
        if m.nv != self.dof or torque_motors(m) != self.dof:
            raise ValueError(f"the driven arm has {m.nv} DOF once the undriven joints are locked, not {self.dof}")
        self.model = m
        d = self.data = mujoco.MjData(m)
        scale = np.full(m.nbody, float(mass_scale))
        for name, factor in (body_mass_scale or {}).items():
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            if b < 0:
                bodies = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, m.nbody)]
                raise UnknownBody(f"no body named {name!r}; the model's bodies: {', '.join(map(str, bodies))}")
            scale[b] *= float(factor)
        self.mass_scale = scale  # each body's
        if (scale != 1.0).any():
            m.body_mass[:] *= scale
            m.body_inertia[:] *= scale[:, None]
            mujoco.mj_setConst(m, d)  # the constants derived from the masses (subtree masses, inverse weights)
            mujoco.mj_resetData(m, d)
        if not gravity:
            m.opt.gravity[:] = 0.0
        lib = ctypes.CDLL(c_library())
        address = lambda fn: int(ctypes.cast(getattr(lib, fn), ctypes.c_void_p).value)  # noqa: E731
        # [mj_forward, mj_inverse, the mjModel, the mjData]
        self.entry = np.array([address("mj_forward"), address("mj_inverse"), int(m._address), int(d._address)],
                              dtype=np.int64)
        self.qpos, self.qvel, self.qacc = d.qpos, d.qvel, d.qacc
        self.qfrc_applied, self.qfrc_inverse = d.qfrc_applied, d.qfrc_inverse
