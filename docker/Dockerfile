# One image for every mua-nbv service; the command picks the service:
#   docker run --rm --network host mua-nbv estimator --listen tcp/0.0.0.0:7460
#   docker run --rm --network host mua-nbv planner   --listen tcp/0.0.0.0:7461 --connect tcp/HOST_A:7460
# Build from the repository root (.dockerignore keeps .venv, .git, reports and caches out of the context):
#   docker build -f docker/Dockerfile -t mua-nbv .
FROM python:3.11-slim-bookworm

# open3d-cpu links these and fails to import without them.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgl1 libegl1 libx11-6 libudev1 \
 && rm -rf /var/lib/apt/lists/*

# Compiled planner kernels live here: precompiled below, readable and writable by any uid the
# container runs as (compose's MUA_UID), so no container compiles on its first plan.
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/opt/mua-nbv/numba-cache
WORKDIR /opt/mua-nbv
COPY pyproject.toml constraints.txt README.md ./
COPY mua_config ./mua_config
COPY estimator ./estimator
COPY mapping ./mapping
COPY planner ./planner
COPY bridge ./bridge
COPY sim ./sim
COPY mua_bench ./mua_bench
# configs/ (every key at its default) and examples/ are read with --config /opt/mua-nbv/configs/...
COPY configs ./configs
COPY examples ./examples
# The base dependencies are everything a command needs (reports' matplotlib, record's mcap) plus the
# extras in EXTRAS: dask (the experiment executor) by default. The viewer extra (rerun, ~190 MB) is not
# in the image: every --viewer mode (connect and save too) logs through rerun's SDK, so it ends with the
# one-line missing-extra error; build with --build-arg EXTRAS=dask,viewer to include it.
ARG EXTRAS=dask
RUN pip install -c constraints.txt ".[${EXTRAS}]" \
 && mkdir -p "$NUMBA_CACHE_DIR" \
 && mua-nbv warmup \
 && chmod -R a+rwX "$NUMBA_CACHE_DIR" \
 && useradd --create-home --uid 1000 mua
USER mua
WORKDIR /home/mua

# Healthchecks are the compose services' (a service's ready file): the image also runs one-shot commands.
HEALTHCHECK NONE

# The ports the compose file gives the estimator and the planner (each service is told with --listen).
EXPOSE 7460/tcp 7461/tcp
ENTRYPOINT ["mua-nbv"]
CMD ["--help"]
