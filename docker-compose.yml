# Real-time demo: `docker compose up --build` runs scenarios/paper.yaml with the robot, the network
# shim and the cloud in their own containers, each a zenoh client of the router, and streaming to a
# Rerun web viewer: open http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy
# (the browser reaches the viewer's gRPC proxy on the published port 9876).
# Per-process files land in ./runs/compose; `collect` writes metrics.json, timeseries.npz and
# recording.rrd there once robot, shim and cloud have finished (`clear` empties it first).
# tests/test_compose.py runs these same commands on loopback, so keep them in list form.
version: "3.8"  # read by docker-compose 1.x; Compose v2 ignores it

x-image: &image
  build: .
  image: delaylab:latest

x-node: &node
  <<: *image
  volumes:
    - ./runs/compose:/runs
  depends_on:
    clear:
      condition: service_completed_successfully
    router:
      condition: service_started
    viewer:
      condition: service_started

services:
  clear:
    <<: *image
    volumes:
      - ./runs/compose:/runs
    command: ["python", "-m", "delaylab.realtime", "clear", "--out", "/runs"]

  router:
    <<: *image
    # --low-latency as the scenario's realtime.zenoh_low_latency (default true): every session of a run must agree.
    command: ["python", "-m", "delaylab.transport", "router", "--listen", "tcp/0.0.0.0:7447", "--low-latency"]

  viewer:
    <<: *image
    command: ["rerun", "--serve-web", "--port", "9876", "--web-viewer-port", "9090"]
    ports:
      - "9090:9090"  # web viewer (HTTP)
      - "9876:9876"  # gRPC proxy the processes stream to and the browser reads from

  robot:
    <<: *node
    command: ["python", "-m", "robot_node", "scenarios/paper.yaml",
              "--mode", "client", "--connect", "tcp/router:7447",
              "--out", "/runs", "--run-id", "paper-compose", "--viewer", "rerun+http://viewer:9876/proxy"]

  shim:
    <<: *node
    restart: on-failure
    command: ["python", "-m", "delaylab.shim", "scenarios/paper.yaml",
              "--mode", "client", "--connect", "tcp/router:7447",
              "--out", "/runs", "--run-id", "paper-compose", "--viewer", "rerun+http://viewer:9876/proxy"]

  cloud:
    <<: *node
    restart: on-failure
    command: ["python", "-m", "cloud_node", "scenarios/paper.yaml",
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
