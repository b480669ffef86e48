# One image for every mua-nbv service; the command picks the service:
#   docker run --rm --network host mua-nbv estimator --listen tcp/0.0.0.0:7460
#   docker run --rm --network host mua-nbv planner   --listen tcp/0.0.0.0:7461 --connect tcp/HOST_A:7460
# Build from the repository root:  docker build -f docker/Dockerfile -t mua-nbv .
FROM python:3.11-slim-bookworm

# open3d-cpu links these four and fails to import without them; iproute2 only for the netns tests.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgl1 libegl1 libx11-6 libudev1 \
 && rm -rf /var/lib/apt/lists/*

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /opt/mua-nbv
COPY pyproject.toml constraints.txt README.md ./
COPY mua_config ./mua_config
COPY estimator ./estimator
COPY mapping ./mapping
COPY planner ./planner
COPY bridge ./bridge
COPY sim ./sim
# The base dependencies are everything a command needs (reports' matplotlib, record's mcap); the
# viewer extra (rerun) is left out of the image: --viewer connect ADDR needs no local viewer anyway.
RUN pip install -c constraints.txt . \
 && useradd --create-home --uid 1000 mua
USER mua
WORKDIR /home/mua

# The ports the compose file gives the estimator and the planner (each service is told with --listen).
EXPOSE 7460/tcp 7461/tcp
ENTRYPOINT ["mua-nbv"]
CMD ["--help"]
