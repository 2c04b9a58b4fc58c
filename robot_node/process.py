"""The robot process: the lockstep's RobotNode, paced to the wall clock at the physics rate.

The robot owns the run's time base: once its peers are up it fixes the epoch
(the wall-clock instant of its t = 0, announced on the epoch key now and every
``realtime.epoch_period_s``) and steps k at t_k = k dt.  At each deadline it
first publishes the state computed in the previous step, q(t_k), so no sample
leaves before its sample time, then hands the commands that arrived to the
node, which applies the newest and steps the plant to t_k+1.
"""

from __future__ import annotations

import time
from functools import partial

from delaylab.core.messages import TorqueCommand
from delaylab.edges.transport import Inbox
from delaylab.edges.wire import Epoch, encode
from delaylab.results.divergence import diverged
from delaylab.results.exits import EXIT_FAILED, EXIT_OK
from delaylab.results.summary import overruns_text
from delaylab.runtime.clock import Pacer, tune_for_realtime
from delaylab.runtime.process import Process, run_process
from delaylab.scenario import build
from delaylab.scenario.faults import clock_faults, node_time


def run(proc: Process) -> int:
    proc.warm_up()
    me = proc.member
    sc, rt, keys, log = me.sc, proc.rt, me.keys, me.log
    plant = build.make_plant(sc)
    robot = build.make_robot(sc, plant)
    n = plant.dof
    desired = build.make_trajectory(sc, n)  # for the recording's tracking error and desired path only
    q0 = build.joint_vector(sc.robot.q0, n, "robot.q0")
    qd0 = build.joint_vector(sc.robot.qd0, n, "robot.qd0")
    dt = sc.physics.dt
    steps = int(round(sc.duration_s / dt))
    limit = sc.metrics.divergence_limit
    timeout = sc.robot.watchdog.timeout_s
    names = [sc.predictor.name] + [s.name for s in sc.shadows]
    clock = clock_faults(sc.faults, "robot")

    inbox = Inbox()
    proc.subscribe_stamped(keys.torque, inbox)
    me.go_live()
    # A fleet's layout (one tab per robot) comes from the cloud, which knows them all.
    logger = proc.live_logger(names, sc.predictor.name, flush_interval=1.0, blueprint=not proc.sc.fleet)
    chain_points = plant.chain_points

    def tracking_error(t, q):
        return desired(t)[0] - q

    def ee_desired_path():
        """The reference's end-effector path over the run, sampled at the logging rate."""
        stride = max(1, round(1.0 / (rt.log_rate_hz * dt)))
        return chain_points([desired(k * dt)[0] for k in range(0, steps, stride)])[:, -1]

    # The robot records what only it knows, the true arm and the tracking error; the cloud the predicted and
    # delayed arms and the prediction errors.
    logger.declare_arm("true", ee_desired=ee_desired_path)
    rows = me.rows("", [("t", 0), ("q", n), ("qd", n), ("tau", n), ("tau_cmd", n), ("safe", 0),
                          ("lateness", 0), ("t_wake", 0)])
    log.info("waiting for the shim and the cloud")
    if not me.wait_for_peers(("shim", "cloud"), rt.startup_timeout_s):
        if proc.stop.is_set():
            return EXIT_OK
        log.error("shim and cloud not both up within %.0f s", rt.startup_timeout_s)
        return EXIT_FAILED

    pending = robot.start(0.0, q0, qd0)
    # The first flush also sends the series styles (~20 ms): do it now, not inside a step.
    logger.log_tick(0.0, q=plant.q, qd=plant.qd, tau=robot.tau_applied, watchdog_safe=0.0,
                    e_track=partial(tracking_error, 0.0, plant.q))
    logger.log_arm(0.0, true=partial(chain_points, plant.q))
    logger.flush()
    # Last: threads this one starts from now on would inherit SCHED_FIFO, and link and recording are up.
    refused = tune_for_realtime(fifo_priority=rt.robot_priority)
    if refused:
        log.info("%s: stepping with normal scheduling", refused)
    me.status["sched_fifo_priority"] = 0 if refused else rt.robot_priority
    refused = proc.link.raise_io_priority(rt.io_priority)
    if refused:
        log.info("%s: zenoh I/O threads under normal scheduling", refused)
    me.status["io_fifo_priority"] = 0 if refused else rt.io_priority
    wall, perf = time.time(), time.perf_counter()
    me.set_epoch(wall + rt.start_lead_s)
    perf0 = perf + rt.start_lead_s
    publish = proc.link.publish
    publish(keys.epoch, encode(Epoch(sc.robot.id, 0, -rt.start_lead_s, -rt.start_lead_s, me.epoch_unix_s)))
    epoch_seq = 1
    next_epoch = 0.0
    pacer = Pacer(time.perf_counter, rt.spin_s)
    accept = me.accept
    was_safe = False
    diverged_at = None
    overruns = published = 0
    k = 0
    # Where the loop is, in every checkpoint (`up`'s progress line reads it): the closure reads k and overruns
    # as they are when the checkpoint thread calls it.
    me.more_traffic = lambda: {"progress": {"t": k * dt, "steps": k, "overruns": overruns, "safe": bool(robot.safe)}}
    while k < steps and not proc.stop.is_set():
        t = k * dt
        deadline = perf0 + t
        woke = pacer.wait_until(deadline)
        for m in pending:
            publish(keys.joint_state_raw, encode(m))
        published += len(pending)
        if t >= next_epoch:
            publish(keys.epoch, encode(Epoch(sc.robot.id, epoch_seq, t, t, me.epoch_unix_s)))
            epoch_seq += 1
            next_epoch += rt.epoch_period_s
        items = inbox.drain()
        commands = [m for _, m, _ in accept(items, TorqueCommand, t)] if items else []
        q, qd = plant.q.copy(), plant.qd.copy()
        # The node ticks at its clock's reading (the scenario's clock_offset faults); the pacing and rows keep t.
        pending = robot.tick(node_time(clock, "robot", t), commands)
        tau = robot.tau_after_limit()
        rows.add(t, q, qd, tau, robot.tau_commanded, robot.safe, woke - deadline, woke - perf0)
        # Callables: computed only when due, at the logging rate (chain_points ~17 us, the reference ~3 us).
        logger.log_tick(t, q=q, qd=qd, tau=tau, watchdog_safe=float(robot.safe),
                        e_track=partial(tracking_error, t, q))
        logger.log_arm(t, true=partial(chain_points, q))
        if robot.safe != was_safe:
            was_safe = robot.safe
            if was_safe:
                log.warning("watchdog: no fresh command for %.3f s at t = %.3f s: safe mode (%s torque)", timeout, t,
                            sc.robot.watchdog.action)
            else:
                log.info("watchdog: commands resumed at t = %.3f s, leaving safe mode", t)
        if woke - deadline > dt:
            overruns += 1
        k += 1
        if diverged(q, limit) or diverged(qd, limit):  # the q, qd of step k, at t_k
            diverged_at = t
            log.error("diverged at t = %.3f s (|q| or |qd| over %g or not finite)", t, limit)
            break
    me.status.update(
        completed=k == steps and diverged_at is None, steps=k, diverged_at=diverged_at,
        wall_time_s=time.perf_counter() - perf0,
        counters={"robot": robot.counters(), "overruns": overruns, "published": published},
    )
    counters = robot.counters()
    if counters["watchdog_entries"]:
        log.info("watchdog: %d safe-mode entries, %.3f s in safe mode", counters["watchdog_entries"],
                 counters["watchdog_safe_s"])
    log.info("robot done: %d of %d steps; %s", k, steps, overruns_text(overruns, k, dt, "step",
                                                                 "the steps after it ran at once to catch up"))
    return EXIT_FAILED if diverged_at is not None else EXIT_OK


def main(argv: list[str] | None = None) -> int:
    return run_process("robot", "python -m robot_node", "The robot: MuJoCo paced to the wall clock, over Zenoh.",
                       run, argv)
