# The EmbodiSwap stack: Prefect server, the dashboard, a flow worker, and a Dask cluster for
# scale-out (choose runner "dask" with address tcp://dask-scheduler:8786 in the form).
# Untested here (no Docker engine on the development machine); see docker/README.md.
#
#   docker compose -f docker/compose.yaml up --build
#   docker compose -f docker/compose.yaml up --scale dask-worker=4
#
# Ports are published on 127.0.0.1 only. Datasets live in the `data` volume, at /data in
# every container, so a path means the same thing to the dashboard, the worker and Dask.

x-app: &app
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: embodiswap:latest
  volumes:
    - data:/data
  environment:
    PREFECT_API_URL: http://prefect-server:4200/api
    PREFECT_RUNNER_POLL_FREQUENCY: "2"

services:
  # Postgres behind the Prefect server: SQLite carried four dataset runs at once on one server in
  # tests/faults/check_server_load.py, but many runs (each step of each clip is a task run with
  # its state writes) want Postgres. Remove this service and the connection URL below for SQLite.
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: prefect
      POSTGRES_PASSWORD: prefect
      POSTGRES_DB: prefect
    volumes:
      - prefect-db:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U prefect -d prefect"]
      interval: 5s
      retries: 30

  prefect-server:
    <<: *app
    command: ["prefect", "server", "start", "--host", "0.0.0.0", "--port", "4200"]
    environment:
      PREFECT_HOME: /data/.prefect
      # asyncpg comes with Prefect; the server creates its tables on start
      PREFECT_API_DATABASE_CONNECTION_URL: postgresql+asyncpg://prefect:prefect@postgres:5432/prefect
      # The UI in the browser talks to the API through the published port.
      PREFECT_UI_API_URL: http://127.0.0.1:4200/api
    ports:
      - "127.0.0.1:4200:4200"
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:4200/api/health')"]
      interval: 5s
      retries: 30

  dashboard:
    <<: *app
    # The flows are served by the worker service, not inside the dashboard (--no-flows).
    command: ["embodiswap", "dashboard", "--host", "0.0.0.0", "--port", "8765", "--viewer-port", "9090",
              "--data-root", "/data", "--no-flows", "--prefect-ui", "http://127.0.0.1:4200",
              # the one scheduler the web form may send runs to (network settings are refused otherwise)
              "--allow-dask", "tcp://dask-scheduler:8786"]
    ports:
      - "127.0.0.1:8765:8765"
      - "127.0.0.1:9090:9090"
    depends_on:
      prefect-server:
        condition: service_healthy

  worker:
    <<: *app
    # Serves the dashboard's deployment (flow.serve); each flow run is a subprocess of it.
    command: ["python", "-m", "embodiswap.flows.dashboard.deployment", "--data-root", "/data"]
    depends_on:
      prefect-server:
        condition: service_healthy

  dask-scheduler:
    <<: *app
    # The preload imports Prefect and the pipeline once (the scheduler unpickles every task graph).
    command: ["dask", "scheduler", "--host", "0.0.0.0", "--port", "8786", "--dashboard-address", ":8787",
              "--preload", "embodiswap.flows.dask_preload"]
    ports:
      - "127.0.0.1:8787:8787"

  dask-worker:
    <<: *app
    # One process and one thread per worker: PyBullet holds the GIL (DESIGN.md). PREFECT_API_URL
    # (from x-app) makes its task runs report to the stack's server instead of starting their own.
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "1", "--nthreads", "1", "--preload", "embodiswap.flows.dask_preload"]
    depends_on:
      - dask-scheduler

volumes:
  data:
  prefect-db:
