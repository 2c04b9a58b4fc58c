# Real-time demo: `docker compose up --build` runs scenarios/paper.yaml with the robot, the network
# shim and the cloud in their own containers, each a zenoh client of the router, and streaming to a
# Rerun web viewer: open http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy
# (the browser reaches the viewer's gRPC proxy on the published port 9876).
# Per-process files land in ./runs/compose; `collect` writes metrics.json, timeseries.npz and
# recording.rrd there once robot, shim and cloud have finished (`clear` empties it first).
# Every message is authenticated with fresh keys per `up`: `key` derives each node's own keys (those of what
# its role signs and checks) and writes them into a volume that only that node mounts; the run's master key is
# written nowhere.  So a process that reaches the router cannot command the robot, and neither can the robot
# or the cloud container (only the shim's keys sign what the robot obeys).  The viewer's ports are published
# on the host's loopback only; the router's on none (the nodes reach it on compose's network).
# Every service runs as the image's unprivileged user `delaylab` (uid 10001), but `clear`, which runs as root
# only to empty ./runs/compose and hand it to that user (Docker creates a missing bind-mounted folder as
# root).  rtprio lets the unprivileged nodes and router take SCHED_FIFO where the host allows it.
# tests/test_compose.py runs these same commands on loopback, so keep them in list form.
version: "3.8"  # read by docker-compose 1.x; Compose v2 ignores it

x-image: &image
  build: .
  image: delaylab:latest

x-node: &node
  <<: *image
  ulimits:
    rtprio: 95
  depends_on:
    clear:
      condition: service_completed_successfully
    key:
      condition: service_completed_successfully
    router:
      condition: service_started
    viewer:
      condition: service_started

services:
  clear:
    <<: *image
    user: root
    volumes:
      - ./runs/compose:/runs
    command: ["python", "-m", "delaylab.realtime", "clear", "--out", "/runs", "--owner", "delaylab"]

  key:
    <<: *image
    volumes:
      - keys-robot:/keys/robot
      - keys-shim:/keys/shim
      - keys-cloud:/keys/cloud
    command: ["python", "-m", "delaylab.realtime", "keys", "scenarios/paper.yaml", "--out", "/keys"]

  router:
    <<: *image
    ulimits:
      rtprio: 95
    # --low-latency as the scenario's realtime.zenoh_low_latency (default true): every session of a run must agree.
    # 0.0.0.0 inside its container: reachable on compose's network, published on no host port.
    # Its I/O threads forward every hop: SCHED_FIFO 45 as the nodes' (realtime.io_priority), where the host allows.
    command: ["python", "-m", "delaylab.transport", "router", "--listen", "tcp/0.0.0.0:7447", "--low-latency",
              "--io-priority", "45"]

  viewer:
    <<: *image
    command: ["rerun", "--serve-web", "--port", "9876", "--web-viewer-port", "9090"]
    ports:
      - "127.0.0.1:9090:9090"  # web viewer (HTTP), for this machine's browser only
      - "127.0.0.1:9876:9876"  # gRPC proxy the processes stream to and the browser reads from

  robot:
    <<: *node
    volumes:
      - ./runs/compose:/runs
      - keys-robot:/keys:ro  # its own keys only
    command: ["python", "-m", "robot_node", "scenarios/paper.yaml", "--key-file", "/keys/run.key",
              "--mode", "client", "--connect", "tcp/router:7447",
              "--out", "/runs", "--run-id", "paper-compose", "--viewer", "rerun+http://viewer:9876/proxy"]

  shim:
    <<: *node
    volumes:
      - ./runs/compose:/runs
      - keys-shim:/keys:ro  # its own keys only
    restart: on-failure
    command: ["python", "-m", "delaylab.shim", "scenarios/paper.yaml", "--key-file", "/keys/run.key",
              "--mode", "client", "--connect", "tcp/router:7447",
              "--out", "/runs", "--run-id", "paper-compose", "--viewer", "rerun+http://viewer:9876/proxy"]

  cloud:
    <<: *node
    volumes:
      - ./runs/compose:/runs
      - keys-cloud:/keys:ro  # its own keys only
    restart: on-failure
    command: ["python", "-m", "cloud_node", "scenarios/paper.yaml", "--key-file", "/keys/run.key",
              "--mode", "client", "--connect", "tcp/router:7447",
              "--out", "/runs", "--run-id", "paper-compose", "--viewer", "rerun+http://viewer:9876/proxy"]

  collect:
    <<: *image
    volumes:
      - ./runs/compose:/runs
    depends_on:
      robot:
        condition: service_completed_successfully
      shim:
        condition: service_completed_successfully
      cloud:
        condition: service_completed_successfully
    command: ["python", "-m", "delaylab.realtime", "collect", "scenarios/paper.yaml", "--out", "/runs"]

volumes:  # each node's keys, written by `key`; not host folders
  keys-robot: {}
  keys-shim: {}
  keys-cloud: {}
