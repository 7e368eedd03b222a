# The dlo stack, described once. Two ways to run the same file:
#
#   dlo up [--task 2d] [--clock wall|sim] [--features vision [--cameras 2]] [--record-dir DIR]
#                                                                        local processes, supervised (dlo down stops them)
#   docker compose -f deploy/compose.yaml up --build                     one container per service
#
# Vision in the loop (profile "vision": robot_io renders camera frames, `dlo vision` turns them into feature
# positions, the controller follows those instead of the twin's ground truth). `dlo up --features vision` sets all
# three (and --cameras 2, 3d: DLO_CAMERAS=2, the twin's front and side views, fused by `dlo vision`):
#   COMPOSE_PROFILES=vision DLO_CAMERA_FLAG=--camera DLO_FEATURES=vision docker compose -f deploy/compose.yaml up --build
#
# Variables (${NAME:-default}, as Docker Compose interpolates them; `dlo up` sets them from its options):
#   DLO_TASK        2d | 3d | real2d                       DLO_CLOCK        wall (real time) | sim (lockstep)
#   DLO_DLO         the twin's object (test = held-out)    DLO_RIG          key namespace dlo/<rig>/...
#   DLO_LISTEN      where the router listens               DLO_CONNECT      where every other service connects
#   DLO_RECORD_DIR  where the recorder writes MCAP files   DLO_RUN_DIR      the stack's own state (estimator weights)
#   DLO_FEATURES    twin (ground truth) | vision           DLO_CAMERA_FLAG  --no-camera | --camera (robot_io frames)
#   DLO_REALTIME    1: robot_io, estimator and controller ask for SCHED_FIFO and (4+ cores) a core each; in Docker
#                   that needs `cap_add: [SYS_NICE]` and `ulimits: {rtprio: 99}` on those services
#   DLO_CAMERAS     1 | 2 (3d, vision: front and side views)
#   DLO_PHYSICS     pybullet | mujoco: the twin's engine (robot_io; mujoco has no camera)
#   DLO_BACKEND     twin | ur5                             DLO_UR_SIM       ur5: `dlo ur-sim` stand-ins HOST[,HOST]
#   DLO_UR_SIM_HOST_0, _1  the stand-ins' addresses (default 127.0.0.2, 127.0.0.3)
#
#   DLO_CREDENTIALS a secure stack's credentials folder (`dlo up --secure` makes it): each service's container
#                   mounts only its own role's folder, DLO_CREDENTIALS/<role>/, at /run/dlo/credentials/<role>
#                   and loads the zenoh.json5 there (TLS, its role's password): a client of the router. Locally
#                   `dlo up` shows each process its own folder alone in the same way (services/launcher/isolation.py)
#   DLO_INSECURE    1: let the router listen off loopback without TLS and authentication
#   DLO_PUBLISH     host address Docker publishes the router's port on (default 127.0.0.1, this host only)
#
# The secure variant (TLS, a password per role, the router's access control; make the credentials first with
# `dlo credentials make --dir /srv/dlo/credentials --connect tls/router:7447 --host router --host HOST`):
#   DLO_CREDENTIALS=/srv/dlo/credentials DLO_CONNECT=tls/router:7447 DLO_LISTEN=tls/0.0.0.0:7447 DLO_PUBLISH=0.0.0.0 \
#     docker compose -f deploy/compose.yaml up --build
# The plain variant, for containers on one host: DLO_INSECURE=1 docker compose -f deploy/compose.yaml up --build
#
# x-dlo (read by `dlo up`, ignored by Docker): how a local process is supervised.
#   ready:      port (the router: its TCP port accepts) | alive (its liveliness token dlo/<rig>/alive/<token>)
#   token:      liveliness token name, when it differs from the service name
#   on_failure: restart (up to max_restarts times within restart_window_s, then the stack stops) | stop (the stack stops)
name: dlo

x-dlo-env: &dlo-env
  DLO_CONNECT: ${DLO_CONNECT:-tcp/router:7447}
  DLO_RIG: ${DLO_RIG:-sim}
  DLO_REALTIME: ${DLO_REALTIME:-}

x-dlo-image: &dlo-image
  image: dlo:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  stop_grace_period: 5s

services:
  router:
    <<: *dlo-image
    command: ["dlo", "router", "--listen", "${DLO_LISTEN:-tcp/0.0.0.0:7447}"]
    environment: {<<: *dlo-env, DLO_ROLE: router, DLO_CREDENTIALS: "${DLO_CREDENTIALS:+/run/dlo/credentials/router}", DLO_INSECURE: "${DLO_INSECURE:-}"}
    volumes: ["${DLO_CREDENTIALS:-./no-credentials}/router:/run/dlo/credentials/router:ro"]  # its own folder alone
    ports: ["${DLO_PUBLISH:-127.0.0.1}:7447:7447"]
    restart: on-failure:3
    # every service reconnects by itself within about 0.5 s of the router's return; peers keep talking meanwhile
    x-dlo: {ready: port, on_failure: restart, max_restarts: 3, restart_window_s: 60}

  recorder:
    <<: *dlo-image
    environment: {<<: *dlo-env, DLO_ROLE: recorder, DLO_CREDENTIALS: "${DLO_CREDENTIALS:+/run/dlo/credentials/recorder}"}
    command: ["dlo", "record", "--out", "${DLO_RECORD_DIR:-/data/recordings}"]
    volumes: ["../recordings:/data/recordings", "${DLO_CREDENTIALS:-./no-credentials}/recorder:/run/dlo/credentials/recorder:ro"]
    depends_on: [router]
    restart: on-failure:3
    stop_grace_period: 10s
    x-dlo: {ready: alive, on_failure: restart, max_restarts: 3, restart_window_s: 60}

  # DLO_BACKEND=ur5 with DLO_UR_SIM=HOST[,HOST] (`dlo up --robot ur-sim`): the real ur-rtde and the UR5 backend
  # against the ur_sim_* stand-ins, the twin playing the object (its ends follow the arms' measured poses)
  robot_io:
    <<: *dlo-image
    environment: {<<: *dlo-env, DLO_ROLE: robot_io, DLO_UR_SIM: "${DLO_UR_SIM:-}",
                  DLO_CREDENTIALS: "${DLO_CREDENTIALS:+/run/dlo/credentials/robot_io}"}
    volumes: ["${DLO_CREDENTIALS:-./no-credentials}/robot_io:/run/dlo/credentials/robot_io:ro"]  # its own folder alone
    command: ["dlo", "robot-io", "--backend", "${DLO_BACKEND:-twin}", "--physics", "${DLO_PHYSICS:-pybullet}",
              "--task", "${DLO_TASK:-2d}", "--clock", "${DLO_CLOCK:-wall}", "--dlo", "${DLO_DLO:-test}",
              "${DLO_CAMERA_FLAG:---no-camera}", "--cameras", "${DLO_CAMERAS:-1}"]
    depends_on:
      router: {condition: service_started}
      recorder: {condition: service_started}
      ur_sim_0: {condition: service_started, required: false}
      ur_sim_1: {condition: service_started, required: false}
    restart: "no"
    x-dlo: {ready: alive, on_failure: stop}

  # UR controller stand-ins (profiles ur-sim, ur-sim-2: `dlo up --robot ur-sim` enables one per driven end),
  # each on UR's fixed ports of its own loopback address: local processes only (containers do not share 127.0.0.x)
  ur_sim_0:
    <<: *dlo-image
    command: ["dlo", "ur-sim", "--host", "${DLO_UR_SIM_HOST_0:-127.0.0.2}", "--task", "${DLO_TASK:-2d}", "--arm", "0",
              "--dlo", "${DLO_DLO:-test}"]
    environment: {DLO_REALTIME: "${DLO_REALTIME:-}"}
    profiles: [ur-sim]
    restart: "no"
    x-dlo: {ready: tcp, address: "${DLO_UR_SIM_HOST_0:-127.0.0.2}:30004", on_failure: stop}

  ur_sim_1:
    <<: *dlo-image
    command: ["dlo", "ur-sim", "--host", "${DLO_UR_SIM_HOST_1:-127.0.0.3}", "--task", "${DLO_TASK:-2d}", "--arm", "1",
              "--dlo", "${DLO_DLO:-test}"]
    environment: {DLO_REALTIME: "${DLO_REALTIME:-}"}
    profiles: [ur-sim-2]
    restart: "no"
    x-dlo: {ready: tcp, address: "${DLO_UR_SIM_HOST_1:-127.0.0.3}:30004", on_failure: stop}

  # In lockstep every state gets a frame (camera at 10 Hz of sim time) and every frame an answer with its
  # step, valid or not: the controller waits for the features of the step it is at.
  vision:
    <<: *dlo-image
    environment: {<<: *dlo-env, DLO_ROLE: vision, DLO_CREDENTIALS: "${DLO_CREDENTIALS:+/run/dlo/credentials/vision}"}
    volumes: ["${DLO_CREDENTIALS:-./no-credentials}/vision:/run/dlo/credentials/vision:ro"]  # its own folder alone
    command: ["dlo", "vision", "--source", "bus", "--task", "${DLO_TASK:-2d}", "--cameras", "${DLO_CAMERAS:-1}"]
    profiles: [vision]
    depends_on: [router, recorder]
    restart: on-failure:3
    x-dlo: {ready: alive, on_failure: restart, max_restarts: 3, restart_window_s: 60}

  estimator:
    <<: *dlo-image
    environment: {<<: *dlo-env, DLO_ROLE: estimator, DLO_CREDENTIALS: "${DLO_CREDENTIALS:+/run/dlo/credentials/estimator}"}
    volumes: ["${DLO_CREDENTIALS:-./no-credentials}/estimator:/run/dlo/credentials/estimator:ro"]  # its own folder alone
    command: ["dlo", "estimator", "--task", "${DLO_TASK:-2d}", "--state-file", "${DLO_RUN_DIR:-/data/state}/estimator-${DLO_TASK:-2d}.npz"]
    depends_on: [router, recorder]
    restart: on-failure:3
    x-dlo: {ready: alive, on_failure: restart, max_restarts: 3, restart_window_s: 60}

  controller:
    <<: *dlo-image
    environment: {<<: *dlo-env, DLO_ROLE: controller, DLO_CREDENTIALS: "${DLO_CREDENTIALS:+/run/dlo/credentials/controller}"}
    volumes: ["${DLO_CREDENTIALS:-./no-credentials}/controller:/run/dlo/credentials/controller:ro"]  # its own folder alone
    command: ["dlo", "controller", "--task", "${DLO_TASK:-2d}", "--clock", "${DLO_CLOCK:-wall}",
              "--dlo", "${DLO_DLO:-test}", "--features", "${DLO_FEATURES:-twin}"]
    depends_on: [router, recorder, robot_io, estimator]
    restart: on-failure:3
    x-dlo: {ready: alive, on_failure: restart, max_restarts: 3, restart_window_s: 60}
