"""`embodiswap dashboard`: the web dashboard with a Prefect server, a flow server and the Rerun viewer."""

from __future__ import annotations

import argparse
import sys

from embodiswap.flows.cli_models import port_type


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address of the web page and the Rerun viewer (default: 127.0.0.1, this machine only)")
    parser.add_argument("--port", type=port_type(), default=8765, help="port of the web page (default: 8765)")
    parser.add_argument("--data-root", default="data", help="the folder of the datasets; the app reads and writes nothing outside it (default: ./data)")
    parser.add_argument("--prefect-port", type=port_type(), default=4200,
                        help="port of the Prefect server it starts on 127.0.0.1 when PREFECT_API_URL is unset (default: 4200)")
    parser.add_argument("--prefect-ui", default=None, metavar="URL",
                        help="where the browser reaches Prefect's UI, for links to runs (default: the API's own address)")
    parser.add_argument("--no-flows", dest="serve_flows", action="store_false",
                        help="do not serve the flows here: another process runs `python -m embodiswap.flows.dashboard.deployment`")
    parser.add_argument("--allow-dask", action="append", default=[], metavar="ADDRESS",
                        help="a Dask scheduler address (tcp://host:8786) the web form may send runs to; repeatable "
                             "(default: none: network settings cannot be set from the browser)")
    parser.add_argument("--viewer-port", type=port_type(), default=9090, help="port of the Rerun web viewer, on the same --host (default: 9090)")


def run(args: argparse.Namespace) -> int:
    from embodiswap.flows.dashboard.supervisor import StartError, run_dashboard

    def log(msg: str) -> None:
        print(msg, flush=True)

    try:
        return run_dashboard(args.host, args.port, args.data_root, args.prefect_port, args.viewer_port, log=log,
                             serve_flows=args.serve_flows, prefect_ui_url=args.prefect_ui,
                             allow_network=tuple(args.allow_dask))
    except StartError as exc:
        print(f"embodiswap dashboard: {exc}", file=sys.stderr)
        return 1
