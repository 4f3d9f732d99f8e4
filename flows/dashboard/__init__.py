"""The web dashboard: start and resume dataset flows from a browser, see every clip's state, and
open a clip's Rerun recording.

- `paths`: the data root, the only folder the app reads or writes (every path is checked here).
- `datasets`: summaries of the datasets under the data root, and frames as JPEG.
- `forms`: the "start a dataset" form, generated from `RunRequest` and validated by it.
- `deployment`: the Prefect flow the dashboard starts (`dashboard_run`), served by `flow.serve`.
- `runs`: starting that deployment and reading its runs through the Prefect API.
- `app`: the FastAPI app (pages and JSON API).
- `supervisor`: `embodiswap dashboard`: the Prefect server, the flow server, the Rerun viewer and
  the app, stopped together by one Ctrl-C.
"""
