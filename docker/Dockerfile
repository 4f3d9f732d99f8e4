# One image for every service of the stack (Prefect server, dashboard, flow worker, Dask
# scheduler and workers): the project with its Dask extra on the CPU build of torch.
# Untested here (no Docker engine on the development machine); see docker/README.md.
FROM python:3.11-slim-bookworm

ENV PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1 \
    PREFECT_SERVER_ANALYTICS_ENABLED=false DO_NOT_TRACK=1

WORKDIR /src
# The CPU build of torch first, so nothing resolves torch to a multi-GB CUDA build.
RUN pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
COPY pyproject.toml setup.py README.md ./
COPY flows flows
COPY tasks tasks
COPY models models
COPY robots robots
COPY storage storage
# the versions `make test` last passed with (written by `make constraints`)
COPY docker/constraints.txt /tmp/constraints.txt
RUN pip install -c /tmp/constraints.txt '.[dask]'

RUN useradd --create-home --uid 1000 embodiswap && mkdir /data && chown embodiswap /data
USER embodiswap
WORKDIR /data
VOLUME /data
CMD ["embodiswap", "--help"]
