# sbw-fdi: plant, ECU and can-utils in one image.  Build from the repository root:
#   docker build -f docker/Dockerfile -t sbw-fdi .
FROM python:3.11-slim

RUN apt-get update \
 && apt-get install -y --no-install-recommends can-utils iproute2 \
 && rm -rf /var/lib/apt/lists/*

WORKDIR /src
COPY . /src
# Editable install: the DBC (dbc/sbw.dbc), calibration and scenarios resolve exactly as in a
# checkout, so every default of sbw-ecu / sbw-plant works without extra flags.
RUN test -f README.md || printf '# sbw-fdi\n' > README.md \
 && pip install --no-cache-dir -e /src \
 && useradd --create-home --uid 1000 sbw

# SocketCAN raw sockets need no privilege; only creating a vcan does (the compose "vcan" service).
USER sbw
WORKDIR /home/sbw
# sbw-ecu / sbw-plant stop cleanly (exit 0) on SIGTERM, what `docker stop` sends.
STOPSIGNAL SIGTERM
CMD ["sbw-ecu", "--help"]
