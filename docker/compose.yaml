# Plant, ECU and a candump logger on a SocketCAN interface of the host.
#
#   sudo modprobe vcan                      # once per boot, on the host (the kernel module)
#   docker compose -f docker/compose.yaml up --build
#   docker compose -f docker/compose.yaml down      # SIGTERM: ECU and logger stop cleanly
#
# Variables: SBW_CHANNEL (default vcan0), SBW_SCENARIO (default paper-fig8), SBW_UID/SBW_GID
# (owner of the log files, default 1000).  The log lands in out/docker/bus.log.
name: sbw

x-app: &app
  image: sbw-fdi:latest
  network_mode: host          # SocketCAN interfaces live in the host's network namespace
  init: true                  # forwards SIGTERM, reaps children

services:
  vcan:                       # creates and raises a vcan on the host if it is missing
    <<: *app
    build:
      context: ..
      dockerfile: docker/Dockerfile
    user: root
    cap_add: [NET_ADMIN]
    command:
      - sh
      - -c
      - >-
        case "${SBW_CHANNEL:-vcan0}" in
        vcan*) ip link show "${SBW_CHANNEL:-vcan0}" >/dev/null 2>&1
        || ip link add dev "${SBW_CHANNEL:-vcan0}" type vcan;
        ip link set up "${SBW_CHANNEL:-vcan0}";;
        *) echo "${SBW_CHANNEL:-vcan0}: not a vcan; set its bitrate and bring it up on the host";;
        esac

  candump:
    <<: *app
    user: "${SBW_UID:-1000}:${SBW_GID:-1000}"
    depends_on:
      vcan: {condition: service_completed_successfully}
    volumes:
      - ../out/docker:/logs
    command: ["sh", "-c", "exec candump -L ${SBW_CHANNEL:-vcan0} > /logs/bus.log"]

  ecu:
    <<: *app
    depends_on:
      vcan: {condition: service_completed_successfully}
      candump: {condition: service_started}
    command: ["sbw-ecu", "-i", "socketcan", "-c", "${SBW_CHANNEL:-vcan0}"]

  plant:
    <<: *app
    depends_on:
      ecu: {condition: service_started}
    command: ["sbw-plant", "-i", "socketcan", "-c", "${SBW_CHANNEL:-vcan0}",
              "--scenario", "${SBW_SCENARIO:-paper-fig8}", "--truth"]
