# Four arms, one cloud: the paper's Section 5 loop (paper.yaml) for each of four robots, each
# behind its own network, all served by one cloud process (and one shim process) in real time.
# Only what differs from paper.yaml is written here; each fleet entry changes its robot only.
base: paper.yaml
name: fleet4
description: >
  Four two-link arms tracking the paper's reference through one cloud process running four
  PID-like predictors and controllers; each robot has its own Zenoh namespace, seed and delay process.
# CHOICE: 30 s, enough for every robot's prediction to converge (~1 s) and for 20 s of steady tracking.
duration_s: 30.0
metrics:
  transient_s: 10.0      # CHOICE: errors summarised after 10 s, the slow Ku = 0.1 decay of q(0) - q_d(0) mostly gone

# CHOICE: the robots sample and the cloud controls at 250 Hz (physics stays at 1 kHz): four robot
# processes, a shim and a cloud at 1 kHz need more than this 2-core machine has (measured: ~2.1 cores;
# the cloud then overruns and the watchdogs trip).  README "Many robots" has the figures.
robot:
  publish_every: 4       # one joint-state message every 4 physics steps: 250 Hz
cloud:
  rate_hz: 250

# CHOICE: the four networks span what the predictor handles at 250 Hz.  paper.yaml's per-message
# uniform 0-0.5 s diverges here (FINDING: with 4x fewer messages the freshest one is older, p99
# 116 ms against 65 ms at 1 kHz, beyond the loop's ~42 ms constant-delay margin), so no robot has it.
# Seeds are the scenario seed + the robot's index unless given.
fleet:
  - id: arm0             # a random delay: per-message uniform 0-0.2 s
    set:
      network.measurement.delay: {kind: uniform, low: 0.0, high: 0.2}
  - id: arm1             # a shorter random delay: per-message uniform 0-0.1 s
    set:
      network.measurement.delay: {kind: uniform, low: 0.0, high: 0.1}
  - id: arm2             # a busy Wi-Fi link both ways: heavy-tailed delay and ~1 % bursty loss
    set:
      network.measurement: {preset: wifi}
      network.command: {preset: wifi}
  - id: arm3             # a steady 30 ms link, inside the constant-delay margin, and a different start
    set:
      network.measurement.delay: {kind: constant, value: 0.03}
      robot.q0: [-0.1, 0.2]

realtime:
  # CHOICE: four robot processes, a shim and a cloud share this 2-core machine: a robot that spins
  # the last 0.2 ms before each step (paper.yaml's pacing) would take 0.8 of a core between them,
  # starving the cloud.  Here they sleep to each deadline (tick lateness ~0.1 ms instead of ~0.01 ms).
  spin_s: 0.0
