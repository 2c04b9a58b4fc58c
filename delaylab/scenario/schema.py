"""The scenario schema: one typed, validated object that says everything a run does.

Seeds live here.  Loading (YAML, ``base:``, ``--set path.to.field=value`` in Drake
``hardware_sim`` style) is :mod:`delaylab.scenario.load`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import Field, field_validator, model_validator

from delaylab.scenario.cloud import ControllerSpec, PidPredictorSpec, PredictorSpec, TrackingControllerSpec
from delaylab.scenario.faults import Fault
from delaylab.scenario.fields import Gain, NonNegFloat, PosFloat, Strict, gain
from delaylab.scenario.network import Network
from delaylab.scenario.realtime import RealtimeSpec

class ScenarioError(ValueError):
    """A scenario that cannot be run as written; the message names the field."""


_Strict = Strict
_gain = gain


# ---------------------------------------------------------------- physics and robot


class Physics(_Strict):
    model: str = "../models/arm2.xml"  # MJCF path, relative to the scenario file's folder
    dt: PosFloat = 0.001  # physics step [s]
    integrator: Literal["euler", "implicitfast", "implicit", "rk4"] = "euler"  # MuJoCo integrator


class EnvironmentForce(_Strict):
    damping: float = 0.01  # f_e = damping * qd + ...   [N m s/rad]
    sine: float = 0.05  # ... + sine * sin(q)        [N m]   (Section 5: f_e = 0.01 qd + 0.05 sin(q))


class Watchdog(_Strict):
    timeout_s: PosFloat = 0.1  # no fresh command for this long (or a command older than this) -> safe mode [s]
    action: Literal["zero", "damping"] = "zero"  # safe mode torque: zero, or -damping * qd
    damping: NonNegFloat = 0.5  # damping gain of the safe mode [N m s/rad]


class Robot(_Strict):
    id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")] = "arm0"  # robot id, namespaces its messages
    q0: list[float] | None = None  # initial joint positions [rad]; None = all zero
    qd0: list[float] | None = None  # initial joint velocities [rad/s]; None = all zero
    publish_every: Annotated[int, Field(ge=1)] = 1  # physics steps between published joint states
    environment_force: EnvironmentForce = EnvironmentForce()  # the unknown f_e of eq. (1)
    watchdog: Watchdog = Watchdog()  # what the robot does when commands stop coming
    # true: the robot adds its own gravity torque g(q) to the command before the clamp (Franka's torque interface), so
    # the cloud commands the task torque; false: the robot applies the command alone, and the cloud must compensate
    gravity_compensation: bool = False


# ---------------------------------------------------------------- desired trajectory


class SinusoidTrajectory(_Strict):
    kind: Literal["sinusoid"]
    amplitude: list[float]  # A per joint [rad]
    omega: Gain = 0.15  # angular frequency [rad/s], one or per joint
    phase: Gain = 0.0  # [rad]
    offset: Gain = 0.0  # [rad]


class SineComponent(_Strict):
    amplitude: list[float]  # per joint [rad]
    omega: Gain  # [rad/s]
    phase: Gain = 0.0  # [rad]
    offset: Gain = 0.0  # [rad]


class MultiSineTrajectory(_Strict):
    kind: Literal["multisine"]
    components: Annotated[list[SineComponent], Field(min_length=1)]  # summed sinusoids


class StepTrajectory(_Strict):
    kind: Literal["step"]
    initial: list[float]  # q_d before the step [rad]
    final: list[float]  # q_d after the step [rad]
    t_step: NonNegFloat = 1.0  # time of the step [s]
    rise_s: NonNegFloat = 0.0  # cosine ramp length [s]; 0 = ideal step (violates Assumption 1)


Trajectory = Annotated[Union[SinusoidTrajectory, MultiSineTrajectory, StepTrajectory], Field(discriminator="kind")]


class Lockstep(_Strict):
    # How `delaylab run` executes the loop.  python: the node code itself (RobotNode.tick, CloudNode.tick), the
    # reference.  compiled: the same kernels called from one compiled loop (delaylab/runners/rollout.py), several
    # times faster (docs/PERFORMANCE.md) and bit for bit the same (tests/test_engines.py).  auto: compiled
    # where numba imports, MuJoCo's C library can be called and every predictor has kernels.  metrics.json's
    # `engine` says which ran.
    engine: Literal["auto", "python", "compiled"] = "auto"


class ModelMismatch(_Strict):
    mass_scale: PosFloat = 1.0  # every body's mass and inertia tensor in the cloud's copy, times this
    bodies: dict[str, PosFloat] = {}  # body name -> a further factor on that body's mass and inertia tensor


class Cloud(_Strict):
    rate_hz: PosFloat = 1000.0  # cloud tick rate: predictor correction and controller update [Hz]
    receiver: Literal["freshest", "arrival"] = "freshest"  # which delivered measurement the cloud holds
    # The model the cloud knows (model-based f, feedforward): the paper's analytic 2-link arm, or its own MuJoCo
    # copy of physics.model (any arm; needs numba), without the plant's environment force
    model: Literal["two_link_arm", "mujoco"] = "two_link_arm"
    model_mismatch: ModelMismatch = ModelMismatch()  # cloud.model mujoco: how the cloud's copy's masses differ
    # How predictors start: from their q_hat0/qd_hat0 at t = 0, or from the first measurement that
    # arrives (q_hat = y, qd_hat = 0 at its sample time): what a cloud joining a running robot must do.
    initialise: Literal["scenario", "first_measurement"] = "scenario"
    # Sample times further apart than this (the robot may have gone safe meanwhile) start the predictors from
    # the newer measurement, as initialise first_measurement does [s]; null: never, as the paper's predictors
    resync_gap_s: PosFloat | None = None

    @model_validator(mode="after")
    def _mismatch_needs_mujoco(self):
        if self.model != "mujoco" and self.model_mismatch != ModelMismatch():
            raise ValueError("model_mismatch applies to model: mujoco only (the cloud's copy of the MJCF)")
        return self


# ---------------------------------------------------------------- metrics and expectations


class Recovery(_Strict):
    # A fault's recovery ends when the in-loop prediction error (max over joints) is back inside its band and
    # stays there for hold_s.  band None: band_factor times the largest error of the band_window_s ending 0.1 s
    # before the fault (a killed process's last rows are lost), the level of normal operation just before.  The
    # margin is wide because that level follows the reference's phase: on paper.yaml without faults, judged at
    # 105 instants, a factor of 3 over 2 s finds a recovery of 0 at every one, where 1.5 or 2 report up to 1.4 s
    # after no fault at all.  A number: that band [rad], for every fault.
    band: PosFloat | None = None
    band_window_s: PosFloat = 2.0  # the pre-fault window the band is taken from [s]
    band_factor: Annotated[float, Field(ge=1.0)] = 3.0  # margin over the window's largest error
    hold_s: PosFloat = 1.0  # the error must stay inside the band this long to count as recovered [s]


class MetricsSpec(_Strict):
    transient_s: NonNegFloat = 10.0  # errors are summarised after this time [s]
    convergence_band: PosFloat = 0.01  # prediction error max-norm band for convergence_time_s [rad]
    divergence_limit: PosFloat = 100.0  # |q|, |qd| or |q_hat| beyond this (or non-finite) ends the run as diverged
    # A run whose robot spent more than this fraction of its time in safe mode (watchdog) is unsafe, not ok
    max_safe_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.05
    recovery: Recovery = Recovery()  # how a fault's recovery time is measured (faults:)


class Bound(_Strict):
    min: float | None = None  # the metric must be >= min
    max: float | None = None  # the metric must be <= max


METRIC_ROOTS = (
    "tracking_rms",
    "tracking_max",
    "prediction_rms",
    "prediction_max",
    "prediction_velocity_rms",
    "convergence_time_s",
    "effective_delay",
    "shadow",
    "channels",
    "safety",
    "realtime",
    "faults",
)


class FleetRobot(_Strict):
    """One robot of a fleet: its own id (Zenoh namespace, output folder), seed and scenario changes."""

    id: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")]  # robot id: namespace delaylab/<id>/..., folder <out>/<id>
    seed: Annotated[int, Field(ge=0)] | None = None  # seeds this robot's delay processes; None = scenario seed + index
    # changes to the scenario for this robot only, as --set would make them: path -> value
    # (e.g. network.measurement.delay.high: 0.2); not fleet, realtime, name or cloud.rate_hz, which the fleet shares
    set: dict[str, Any] = {}

    @field_validator("set")
    @classmethod
    def _own_fields_only(cls, v):
        for path in v:
            root = path.split(".")[0]
            if root in FLEET_SHARED or path in FLEET_SHARED or path in ("robot.id", "seed"):
                raise ValueError(f"{path!r} cannot differ between robots: the fleet shares "
                                 f"{', '.join(FLEET_SHARED)} (the id and seed are the entry's `id` and `seed`)")
        return v


# Fields one process serving the whole fleet needs to agree on; a FleetRobot's `set` may not touch them.
FLEET_SHARED = ("fleet", "realtime", "name", "source_dir", "cloud.rate_hz")


class Scenario(_Strict):
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$")] = "scenario"  # run label, default output folder
    description: str = ""  # one paragraph for humans
    seed: Annotated[int, Field(ge=0)] = 0  # seeds every random process of the run
    duration_s: PosFloat = 60.0  # simulated time [s]
    physics: Physics = Physics()  # the MuJoCo model and step
    robot: Robot = Robot()  # the robot side
    trajectory: Trajectory = SinusoidTrajectory(kind="sinusoid", amplitude=[0.2, 0.1])  # q_d(t)
    network: Network = Network()  # delay processes per channel
    cloud: Cloud = Cloud()  # the cloud side
    predictor: PredictorSpec = PidPredictorSpec(kind="pid")  # the predictor in the loop
    shadows: list[PredictorSpec] = []  # predictors fed the same measurements, not in the loop
    controller: ControllerSpec = TrackingControllerSpec()  # eq. (56), or a user's own class
    metrics: MetricsSpec = MetricsSpec()  # how errors are summarised
    expectations: dict[str, Bound] = {}  # metric path -> bound; a run that misses one exits 1
    lockstep: Lockstep = Lockstep()  # how the lockstep runner (delaylab run) executes the loop
    realtime: RealtimeSpec = RealtimeSpec()  # real-time runs (delaylab up and its processes): transport, pacing, timeouts
    # several robots, each its own namespace, seed and delay process, served by one cloud (and one shim) process;
    # empty: the one robot of `robot`.  Every entry starts from this scenario and applies its own `set`.
    fleet: list[FleetRobot] = []
    # outages at given run times (partition, delay_spike, cloud_restart, shim_restart, clock_offset), emulated
    # in lockstep and executed by `delaylab up`; each one's recovery is in metrics.json's `faults`
    faults: list[Fault] = []

    # Where the scenario came from; relative paths inside it resolve against this folder.
    source_dir: str = "."

    @field_validator("expectations")
    @classmethod
    def _known_metrics(cls, v):
        for key in v:
            if key.split(".")[0] not in METRIC_ROOTS:
                raise ValueError(f"unknown metric {key!r}; allowed roots: {', '.join(METRIC_ROOTS)}")
        return v

    @model_validator(mode="after")
    def _unique_names(self):
        names = [self.predictor.name] + [s.name for s in self.shadows]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"predictor names must be unique (predictor.name and shadows[].name), repeated: {sorted(dup)}")
        return self

    @model_validator(mode="after")
    def _window_after_transient(self):
        # Errors are summarised over t >= transient_s: a run that ends by then has nothing to judge.
        if self.duration_s <= self.metrics.transient_s:
            raise ValueError(f"metrics.transient_s ({self.metrics.transient_s:g} s) must be less than duration_s "
                             f"({self.duration_s:g} s): errors are summarised after the transient")
        return self

    @model_validator(mode="after")
    def _resync_gap_above_publish_period(self):
        # Consecutive samples are a publish period apart: a shorter gap would restart the predictors on each one.
        gap, period = self.cloud.resync_gap_s, self.robot.publish_every * self.physics.dt
        if gap is not None and gap <= period:
            raise ValueError(f"cloud.resync_gap_s ({gap:g} s) must exceed the publish period ({period:g} s, "
                             "robot.publish_every x physics.dt)")
        return self

    @model_validator(mode="after")
    def _faults_inside_run(self):
        for i, f in enumerate(self.faults):
            if f.at_s >= self.duration_s:
                raise ValueError(f"faults.{i}.at_s ({f.at_s:g} s) must be before duration_s ({self.duration_s:g} s)")
        return self

    @field_validator("fleet")
    @classmethod
    def _unique_ids(cls, v):
        ids = [r.id for r in v]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"robot ids must be unique, repeated: {dup}")
        return v

    def resolve(self, path: str) -> Path:
        p = Path(path)
        return p if p.is_absolute() else (Path(self.source_dir) / p).resolve()
