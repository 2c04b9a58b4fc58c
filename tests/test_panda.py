"""Real arms with gravity: a plant whose motors drive some of the joints (models/panda.xml: 7 motors, 9 DOF),
the actuators the plant refuses, the robot's own gravity compensation, and scenarios/panda.yaml."""

import subprocess
import sys

import mujoco
import numpy as np
import pytest

from delaylab import scenario
from delaylab.cli import main
from delaylab.runners import lockstep
from delaylab.scenario import ScenarioError, build
from robot_node.node import RobotNode
from robot_node.plant import Plant

READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
LIMITS = np.array([87, 87, 87, 87, 12, 12, 12], float)


def test_the_plant_drives_the_panda_s_seven_joints(root):
    plant = Plant(root / "models" / "panda.xml")
    assert plant.dof == 7 and plant.model.nv == 9
    assert plant.joint_names == [f"joint{i}" for i in range(1, 8)]
    assert plant.undriven_joints == ["finger_joint1", "finger_joint2"]
    np.testing.assert_array_equal(plant.tau_high, LIMITS)
    np.testing.assert_array_equal(plant.tau_low, -LIMITS)
    plant.reset(READY)
    assert plant.q.shape == plant.qd.shape == plant.tau_input.shape == (7,)
    np.testing.assert_array_equal(plant.q, READY)
    np.testing.assert_array_equal(plant.data.qpos[7:], 0.0)  # the fingers at the model's reference
    assert plant.inertia(READY).shape == (7, 7) and plant.bias_force(READY, np.zeros(7)).shape == (7,)
    assert plant.chain_points(np.array([READY, READY])).shape == (2, 8, 3)  # 7 joints and the flange


def test_the_environment_force_acts_on_the_driven_joints_only(root):
    plant = Plant(root / "models" / "panda.xml", env_damping=0.01, env_sine=0.05)
    bare = mujoco.MjModel.from_xml_path(str(root / "models" / "panda.xml"))
    np.testing.assert_array_equal(plant.model.dof_damping, bare.dof_damping + np.r_[np.full(7, 0.01), 0, 0])
    plant.reset(READY)
    plant.step(np.zeros(7))
    np.testing.assert_array_equal(plant.data.qfrc_applied, np.r_[-0.05 * np.sin(READY), 0.0, 0.0])


def _hold(plant, seconds=2.0):
    """The robot node from rest at the ready pose with no command: the watchdog's zero torque throughout."""
    robot = RobotNode("arm0", plant)
    robot.start(0.0, READY)
    steps = int(round(seconds / plant.dt))
    for k in range(steps):
        robot.tick(k * plant.dt, [])
    return np.abs(plant.q - READY).max()


def test_with_gravity_compensation_zero_torque_holds_the_pose(root):
    """The robot adds g(q) itself (Franka's torque interface): commanded zero, the arm stays put for 2 s."""
    assert _hold(Plant(root / "models" / "panda.xml", gravity_compensation=True)) < 1e-9
    # Without it the arm falls: joint 4 carries 18.7 N m of gravity at this pose.
    assert _hold(Plant(root / "models" / "panda.xml")) > 0.5


def test_the_gravity_torque_is_added_before_the_clamp(root):
    """Applied = clip(tau + g(q), limits) on each driven joint, tau itself unclamped; nothing on the fingers."""
    plant = Plant(root / "models" / "panda.xml", gravity_compensation=True)
    assert np.isinf(plant.tau_low).all() and np.isinf(plant.tau_high).all()
    np.testing.assert_array_equal(plant.torque_high, LIMITS)
    plant.reset(READY)
    g = plant.bias_force(READY, np.zeros(7))  # at rest qfrc_bias is the gravity torque
    assert abs(g[3]) > 18
    tau = np.array([100.0, -100.0, 5.0, 80.0, 11.5, -11.5, 3.0])  # joint 4: 80 + 18.7 is beyond 87
    plant.step(tau)
    applied = plant.data.qfrc_actuator.copy()
    np.testing.assert_allclose(applied[:7], np.clip(tau + g, -LIMITS, LIMITS), rtol=0, atol=1e-12)
    assert applied[3] == 87.0 and applied[0] == 87.0
    np.testing.assert_array_equal(applied[7:], 0.0)
    np.testing.assert_array_equal(plant.data.ctrl, tau)


def test_the_recorded_torque_is_what_mujoco_applied_after_its_limit(root):
    """With the robot's gravity compensation, RobotNode.tau_after_limit (what every engine and the real-time
    robot record as tau) is MuJoCo's own actuator force less the gravity torque it added: the command where
    tau + g(q) is inside the limits, bit for bit, and the limit less g(q) where it is not."""
    from delaylab.core.messages import TorqueCommand

    plant = Plant(root / "models" / "panda.xml", gravity_compensation=True)
    robot = RobotNode("arm0", plant, watchdog_timeout=1.0)
    robot.start(0.0, READY)
    inside = np.array([1.0, -2.0, 0.5, 3.0, 0.2, -0.2, 0.1])
    beyond = np.array([100.0, -100.0, 5.0, 80.0, 11.5, -11.5, 3.0])  # joint 4: 80 + 18.7 is beyond 87
    for k, tau in enumerate([inside, beyond, inside, -beyond]):
        robot.tick(k * 1e-3, [TorqueCommand("arm0", k, k * 1e-3, k * 1e-3, tau)])
        d = plant.data
        mujoco_applied = d.qfrc_actuator[:7] - d.qfrc_gravcomp[:7]
        recorded = robot.tau_after_limit()
        np.testing.assert_allclose(recorded, mujoco_applied, rtol=0, atol=1e-12)
        total = tau + d.qfrc_gravcomp[:7]
        inside_limits = (-LIMITS <= total) & (total <= LIMITS)
        np.testing.assert_array_equal(recorded[inside_limits], tau[inside_limits])
        assert inside_limits.all() == (tau is inside)
    # Without compensation the recorded torque is the applied one, the clamp being the robot's own.
    plain = RobotNode("arm0", Plant(root / "models" / "panda.xml"), watchdog_timeout=1.0)
    plain.start(0.0, READY)
    plain.tick(0.0, [TorqueCommand("arm0", 0, 0.0, 0.0, beyond)])
    assert plain.tau_after_limit() is plain.tau_applied
    np.testing.assert_array_equal(plain.tau_applied, np.clip(beyond, -LIMITS, LIMITS))


def test_a_model_with_its_own_gravcomp_is_refused_with_compensation(tmp_path, root):
    text = (root / "models" / "panda.xml").read_text().replace('<body name="link3"', '<body name="link3" gravcomp="1"')
    path = tmp_path / "own.xml"
    path.write_text(text)
    Plant(path)  # the model as written
    sc = scenario.load(root / "scenarios" / "panda.yaml", [f"physics.model={path}"])
    with pytest.raises(ScenarioError, match="robot.gravity_compensation: own.xml: body 'link3' has its own gravcomp"):
        build.make_plant(sc)


def test_compensation_is_the_arm_s_only(tmp_path, root):
    """A free body beside the arm (undriven, no motor anywhere on it) still falls; a ball joint on the arm, which
    MuJoCo could not leave uncompensated, is refused."""
    text = (root / "models" / "panda.xml").read_text()
    box = ('<body name="box" pos="1 0 1"><freejoint/><inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>'
           '</body></worldbody>')
    path = tmp_path / "box.xml"
    ready = '0.7853981633974483 0 0"/>'  # the keyframe's last joints: the fingers
    path.write_text(text.replace("</worldbody>", box).replace(ready, '0.7853981633974483 0 0 1 0 1 1 0 0 0"/>'))
    plant = Plant(path, gravity_compensation=True)
    assert plant.undriven_joints == ["finger_joint1", "finger_joint2", None]
    assert _hold(plant, 1.0) < 1e-9
    assert plant.data.qpos[9 + 2] < 1 - 4.8  # the box fell 4.9 m in 1 s
    ball = text.replace('<joint name="finger_joint1" class="finger" axis="0 1 0"/>',
                        '<joint name="wobble" type="ball"/>')
    path = tmp_path / "ball.xml"
    coupling = '<joint name="fingers" joint1="finger_joint2" joint2="finger_joint1" polycoef="0 1 0 0 0"/>'
    ball = ball.replace(coupling, "")
    path.write_text(ball.replace(ready, '0.7853981633974483 1 0 0 0 0"/>'))
    with pytest.raises(ValueError, match="undriven joint 'wobble' on the arm is a ball or free joint"):
        Plant(path, gravity_compensation=True)


ARM = """<mujoco><worldbody><body name="l1"><joint name="j1" axis="0 0 1"/>
<inertial pos="0.5 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/>
<body name="l2" pos="0.5 0 0"><joint name="j2" {j2}/><inertial pos="0.5 0 0" mass="1" diaginertia="1e-3 1e-3 1e-3"/>
</body></body></worldbody>{extra}<actuator>{actuators}</actuator></mujoco>"""
MOTOR1 = '<motor name="m1" joint="j1" ctrlrange="-5 5"/>'

REFUSED = {
    "position": (MOTOR1 + '<position name="servo" joint="j2" kp="10"/>', "'servo'.*biastype affine"),
    "velocity": (MOTOR1 + '<velocity name="damper" joint="j2" kv="1"/>', "'damper'.*biastype affine"),
    "gear": (MOTOR1 + '<motor name="geared" joint="j2" gear="2"/>', "'geared'.*gear is"),
    "gain": (MOTOR1 + '<general name="gain2" joint="j2" gainprm="2"/>', "'gain2'.*gain is not a fixed 1"),
    "filter": (MOTOR1 + '<general name="slow" joint="j2" dyntype="filter" dynprm="0.1"/>', "'slow'.*activation"),
    "tendon": (MOTOR1 + '<motor name="pull" tendon="t"/>', "'pull'.*acts on a tendon"),
    "order": ('<motor name="second" joint="j2"/><motor name="first" joint="j1"/>', "'second'.*driven joints first"),
}


@pytest.mark.parametrize("case", REFUSED)
def test_actuators_other_than_torque_motors_are_refused_naming_the_field(tmp_path, paper_yaml, case):
    actuators, message = REFUSED[case]
    extra = '<tendon><fixed name="t"><joint joint="j2" coef="1"/></fixed></tendon>' if case == "tendon" else ""
    path = tmp_path / f"{case}.xml"
    path.write_text(ARM.format(j2='axis="0 0 1"', extra=extra, actuators=actuators))
    mujoco.MjModel.from_xml_path(str(path))  # MuJoCo itself accepts it
    sc = scenario.load(paper_yaml, [f"physics.model={path}"])
    with pytest.raises(ScenarioError, match=f"physics.model: {case}.xml: actuator {message}"):
        build.make_plant(sc)


def test_a_plain_general_actuator_is_a_torque_motor(tmp_path, paper_yaml):
    path = tmp_path / "general.xml"
    path.write_text(ARM.format(j2='axis="0 0 1"', extra="", actuators=MOTOR1 + '<general name="m2" joint="j2" '
                                                                             'forcerange="-3 3" forcelimited="true"/>'))
    plant = build.make_plant(scenario.load(paper_yaml, [f"physics.model={path}"]))
    assert plant.dof == 2 and plant.tau_high.tolist() == [5.0, 3.0]


@pytest.mark.parametrize("motor", ['<general name="m2" joint="j2"/>', '<motor name="m2" joint="j2"/>'])
def test_a_driven_joint_without_a_finite_torque_limit_is_refused_naming_its_actuator(tmp_path, paper_yaml, capsys,
                                                                                     motor):
    path = tmp_path / "open.xml"
    path.write_text(ARM.format(j2='axis="0 0 1"', extra="", actuators=MOTOR1 + motor))
    with pytest.raises(ScenarioError, match="physics.model: open.xml: actuator 'm2' has no finite torque limit: "
                                            "give it a ctrlrange"):
        build.make_plant(scenario.load(paper_yaml, [f"physics.model={path}"]))
    assert main(["run", str(paper_yaml), "--no-recording", f"--set=physics.model={path}"]) == 2
    assert "actuator 'm2' has no finite torque limit" in capsys.readouterr().err


@pytest.mark.parametrize("text, message", [
    ("<mujoco><worldbody><body", "physics.model: bad.xml: XML parse error"),
    ("<mujoco><worldbody><body><joint/><geom size='0.1'/></body></worldbody></mujoco>",
     "physics.model: bad.xml: the model has no actuators"),
])
def test_a_model_that_does_not_parse_or_has_no_actuators_is_refused(tmp_path, paper_yaml, text, message):
    path = tmp_path / "bad.xml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        build.make_plant(scenario.load(paper_yaml, [f"physics.model={path}"]))


def test_the_cli_exits_2_naming_physics_model(tmp_path, paper_yaml):
    path = tmp_path / "servo.xml"
    path.write_text(ARM.format(j2='axis="0 0 1"', extra="", actuators=REFUSED["position"][0]))
    res = subprocess.run([sys.executable, "-m", "delaylab", "run", str(paper_yaml), "--out", str(tmp_path / "out"),
                          "--no-recording", "--set", f"physics.model={path}"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 2, res.stderr
    assert "physics.model: servo.xml: actuator 'servo' is not a torque motor on a joint" in res.stderr
    assert "Traceback" not in res.stderr


def test_the_panda_scenario_tracks_in_lockstep(root):
    """scenarios/panda.yaml, 8 s (its 5 s transient, then 3 s judged): the model-free PID predictor in the loop,
    gravity compensated by the robot."""
    res = lockstep.run(scenario.load(root / "scenarios" / "panda.yaml",
                                     ["duration_s=8", "lockstep.engine=compiled"]))
    m = res.metrics
    assert m["verdict"] == "ok"
    assert m["tracking_rms"] < 0.05 and m["prediction_rms"] < 1e-3
    # The model-based shadow (the cloud's MuJoCo copy of the Panda) predicts better than the model-free loop.
    assert m["shadow"]["pid_model_based"]["prediction_rms"] < m["prediction_rms"]
    assert np.abs(res.timeseries["tau"]).max() < 1.0  # the task torque: gravity is the robot's own
