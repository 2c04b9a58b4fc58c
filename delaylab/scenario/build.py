"""Turn a validated scenario into the objects of a run: plant, nodes, channels.

Shared by the lockstep runner and the real-time processes, so both run the same
configuration of the same code.
"""

from __future__ import annotations

import math

import numpy as np

from cloud_node.controllers import TrackingController
from cloud_node.model import MODELS, MujocoArm
from cloud_node.node import CloudNode
from cloud_node.predictors import history_capacity, per_joint
from cloud_node.predictors.registry import predictor_class
from cloud_node.receiver import MeasurementReceiver
from cloud_node.trajectory import MultiSine, Sinusoid, Step
from delaylab.core import kernels
from delaylab.network.channel import make_channels
from delaylab.scenario.faults import channel_faults
from delaylab.scenario.plugins import CONTROLLER_METHODS, PREDICTOR_ATTRIBUTES, PREDICTOR_METHODS, make_instance
from delaylab.scenario.schema import Scenario, ScenarioError
from robot_node.node import RobotNode
from robot_node.plant import Dynamics, GravityCompensationError, Plant, UnknownBody


def joint_vector(value, n: int, field: str) -> np.ndarray:
    """A per-joint scenario value (None = zeros) of the model's size; a wrong size is a ScenarioError naming ``field``."""
    if value is None:
        return np.zeros(n)
    try:
        return per_joint(value, n, field)
    except ValueError:
        raise ScenarioError(f"{field}: expected {n} values (the model has {n} joints), got {len(value)}") from None


def _model_path(sc: Scenario):
    path = sc.resolve(sc.physics.model)
    if not path.is_file():
        raise ScenarioError(f"physics.model: no such file {path}")
    return path


def make_plant(sc: Scenario):
    """The plant; an MJCF that does not parse, has no actuators or another actuator than a torque motor on a
    joint is a ScenarioError naming physics.model (robot_node.plant.torque_motors)."""
    path = _model_path(sc)
    env = sc.robot.environment_force
    try:
        return Plant(path, dt=sc.physics.dt, integrator=sc.physics.integrator, env_damping=env.damping,
                     env_sine=env.sine, gravity_compensation=sc.robot.gravity_compensation)
    except ValueError as exc:
        field = "robot.gravity_compensation" if isinstance(exc, GravityCompensationError) else "physics.model"
        raise ScenarioError(f"{field}: {path.name}: {exc}") from None


def make_fault_channels(sc: Scenario, restarts: bool = True):
    """The measurement and command channels with the scenario's faults in them: partitions and delay spikes,
    and (``restarts``, lockstep) the shim's restarts; a scenario without faults gets make_channels' own."""
    return make_channels(sc.network, sc.seed, tuple(channel_faults(sc.faults, c, restarts)
                                                    for c in ("measurement", "command")))


def make_robot(sc: Scenario, plant):
    w = sc.robot.watchdog
    return RobotNode(sc.robot.id, plant, sc.robot.publish_every, w.timeout_s, w.action, w.damping)


def cloud_model(sc: Scenario, dof: int):
    """The cloud's model of the arm, a new one per call (each predictor and the controller keep their own).

    ``mujoco``: the cloud's own MuJoCo copy of physics.model (robot_node.plant.Dynamics, kept alive by the
    MujocoArm), with cloud.model_mismatch, and without gravity when the robot compensates its own; it needs
    numba (its kernels call MuJoCo's C library), so without it it is refused here, naming cloud.model.
    """
    if sc.cloud.model == "mujoco":
        model = _mujoco_model(sc)
    else:
        model = MODELS[sc.cloud.model]()
    if model.dof != dof:
        raise ScenarioError(f"cloud.model: {sc.cloud.model} has {model.dof} joints, the MJCF has {dof}")
    return model


def _mujoco_model(sc: Scenario) -> MujocoArm:
    if not kernels.compiled():
        why = kernels.MISSING or "NUMBA_DISABLE_JIT is set"
        raise ScenarioError(f"cloud.model: mujoco needs compiled kernels (they call MuJoCo's C library): {why}; "
                            "use two_link_arm, or model-free predictors and no feedforward")
    path = _model_path(sc)
    mm = sc.cloud.model_mismatch
    try:
        dynamics = Dynamics(path, mass_scale=mm.mass_scale, body_mass_scale=mm.bodies,
                            gravity=not sc.robot.gravity_compensation)
    except RuntimeError as exc:  # no MuJoCo library to call
        raise ScenarioError(f"cloud.model: mujoco: {exc}") from None
    except ValueError as exc:
        field = "cloud.model_mismatch.bodies" if isinstance(exc, UnknownBody) else "physics.model"
        raise ScenarioError(f"{field}: {path.name}: {exc}") from None
    return MujocoArm(dynamics, dynamics.mass_scale)


def make_trajectory(sc: Scenario, dof: int):
    tr = sc.trajectory
    if tr.kind == "sinusoid":
        joint_vector(tr.amplitude, dof, "trajectory.amplitude")
        return Sinusoid(tr.amplitude, tr.omega, tr.phase, tr.offset)
    if tr.kind == "multisine":
        for i, c in enumerate(tr.components):
            joint_vector(c.amplitude, dof, f"trajectory.components.{i}.amplitude")
        return MultiSine([c.model_dump() for c in tr.components])
    joint_vector(tr.initial, dof, "trajectory.initial")
    joint_vector(tr.final, dof, "trajectory.final")
    return Step(tr.initial, tr.final, tr.t_step, tr.rise_s)


def _model_if_it_fits(sc: Scenario, dof: int):
    """The cloud's model for a user's class that asks for one; None when it does not fit the arm."""
    try:
        return cloud_model(sc, dof)
    except ScenarioError:
        return None


def make_predictor(spec, dof: int, sc: Scenario, field: str):
    if spec.kind == "custom":
        return make_instance(spec.class_, spec.params, field, PREDICTOR_METHODS, PREDICTOR_ATTRIBUTES,
                             name=spec.name, dof=dof, model=_model_if_it_fits(sc, dof))
    cls = predictor_class(spec.kind)
    try:
        if spec.kind == "delayed_output":
            return cls(spec.name, dof)
        model = cloud_model(sc, dof) if spec.f == "model_based" else None
        if spec.kind == "smith":
            return cls(spec.name, dof, model, spec.extrapolation, spec.integration_dt)
        # One history entry per cloud tick (the cloud never ticks faster than its rate); a history longer than
        # the run never holds more than the run's ticks.
        cap = history_capacity(min(spec.history_s, sc.duration_s), 1.0 / sc.cloud.rate_hz)
        if spec.kind == "kalman":  # its kept states and measurements: the same one per cloud tick
            return cls(spec.name, dof, model, spec.process_noise, spec.measurement_noise, spec.history_s,
                       spec.integration_dt, cap)
        if spec.kind == "pid":
            K = per_joint(spec.Ka, dof, f"{field}.Ka") + per_joint(spec.Kb, dof, f"{field}.Kb")
            return cls(spec.name, dof, K, spec.K0, spec.alpha, spec.beta, model, spec.integration_dt,
                       spec.history_s, cap)
        return cls(spec.name, dof, spec.K_prime, spec.injection, model, spec.integration_dt, spec.history_s, cap)
    except ValueError as exc:
        raise ScenarioError(f"{field}.{exc}") from None


def make_cloud(sc: Scenario, dof: int) -> CloudNode:
    predictor = make_predictor(sc.predictor, dof, sc, "predictor")
    shadows = [make_predictor(s, dof, sc, f"shadows.{i}") for i, s in enumerate(sc.shadows)]
    receiver = MeasurementReceiver(sc.cloud.receiver, sc.robot.id, dof)
    # The commands the Smith predictors look back over: as far back as the longest delay they could meet.
    commands = history_capacity(min(5.0, sc.duration_s), 1.0 / sc.cloud.rate_hz)
    return CloudNode(sc.robot.id, dof, predictor, shadows, make_controller(sc, dof), make_trajectory(sc, dof),
                     receiver, commands, resync_gap_s=math.inf if sc.cloud.resync_gap_s is None else sc.cloud.resync_gap_s)


def make_controller(sc: Scenario, dof: int):
    c = sc.controller
    if c.kind == "custom":
        return make_instance(c.class_, c.params, "controller", CONTROLLER_METHODS, dof=dof,
                             model=_model_if_it_fits(sc, dof))
    try:
        Ku = per_joint(c.Kc, dof, "controller.Kc") + per_joint(c.Kd, dof, "controller.Kd")
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    ff = cloud_model(sc, dof) if c.feedforward else None
    return TrackingController(dof, Ku, c.alpha, ff)


def initial_predictions(sc: Scenario, dof: int) -> dict:
    specs = [(sc.predictor, "predictor"), *((s, f"shadows.{i}") for i, s in enumerate(sc.shadows))]
    return {
        s.name: (joint_vector(s.q_hat0, dof, f"{f}.q_hat0"), joint_vector(s.qd_hat0, dof, f"{f}.qd_hat0")) for s, f in specs
    }


def warm_up(sc: Scenario) -> None:
    """Tick a throwaway robot and cloud of ``sc`` a few times, through its channels, so that every kernel they
    call is compiled (or loaded from numba's cache) now: in a real-time loop that first call would stall it."""
    plant = make_plant(sc)
    robot = make_robot(sc, plant)
    cloud = make_cloud(sc, plant.dof)
    meas, cmd = make_channels(sc.network, sc.seed)
    for m in robot.start(0.0):
        meas.send(m, m.t_send)
    cloud.start(0.0, initial_predictions(sc, plant.dof))
    dt = sc.physics.dt
    for k in range(3):
        for c in cloud.tick(k * dt, meas.deliver(k * dt + 1.0)):
            cmd.send(c, k * dt)
        for m in robot.tick(k * dt, cmd.deliver(k * dt + 1.0)):
            meas.send(m, m.t_send)
    cloud.retire(cloud.predictor.name, 0.0)
    # A cloud that starts from its first measurement (a restart, a late start, `initialise: first_measurement`)
    # calls the bank's start kernel instead: compiled now too, or a restarted cloud's first tick would stall.
    late = make_cloud(sc, plant.dof)
    late.start(0.0, None)
    for k in range(3, 6):
        for m in robot.tick(k * dt, cmd.deliver(k * dt + 1.0)):
            meas.send(m, m.t_send)
        late.tick(k * dt, meas.deliver(k * dt + 1.0))
