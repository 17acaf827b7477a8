"""``etid tune``: the subcommand's options and what it runs.

``etid.cli`` calls :func:`add_parser` with its subparsers; nothing here imports the browser
libraries until the command runs, so ``etid --help`` works without the ``tune`` extra.
"""

from __future__ import annotations

import argparse
import socket

HELP = "tune a trial's parameters by hand, live: the seed's §5 procedure on a local web page"
DESCRIPTION = (
    "Serve a local page (127.0.0.1) with the seed's six panels, the trial's data overlaid, one "
    "slider per free parameter and per nuisance parameter, the RMSE of each signal and the "
    "seed's §5 steps. Every slider move re-runs the exact simulator. 'Fit from here' runs "
    "etid's fit from the slider values; 'Save' writes a parameter file for --params."
)


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``etid tune`` and its options on the CLI's subparsers."""
    from etid.cli_common import add_command, add_data_dir, add_trial_source

    s = add_command(
        subparsers,
        "tune",
        cmd_tune,
        help=HELP,
        description=DESCRIPTION,
        examples=[
            "etid tune --trial tube1_t4",
            "etid tune --trial tube1_t4 --fit fits/tube1_t4.json",
            "etid tune --data my_run.csv --rig my_rig.toml --bounds wide --no-browser",
        ],
    )
    add_trial_source(s)
    s.add_argument(
        "--params",
        metavar="NAME|FILE",
        help="start from a parameter set: name or file (default: the trial's hand-tuned set)",
    )
    s.add_argument("--fit", metavar="FILE", help="start from a saved fit (fits/<trial>.json)")
    s.add_argument(
        "--bounds",
        choices=("table", "wide"),
        default="table",
        help="slider ranges: Table 1's or the registry's wide ones (default: %(default)s)",
    )
    s.add_argument("--model", choices=("one", "two"), help="compartments (default: the set's)")
    s.add_argument("--preset", choices=("seed", "evtmod"), help="model preset (default evtmod)")
    s.add_argument(
        "--t-end", type=float, default=None, help="window end, s (default 8, or the fit's)"
    )
    s.add_argument(
        "--identify",
        metavar="FILE",
        help="identification result with 95 %% intervals to draw on the sliders "
        "(default: fits/<trial>.identify.json when it exists)",
    )
    s.add_argument(
        "--port",
        type=int,
        default=5006,
        help="port on 127.0.0.1, 0 for a free one (default: %(default)s)",
    )
    s.add_argument("--no-browser", action="store_true", help="do not open a browser")
    add_data_dir(s)
    return s


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def cmd_tune(args: argparse.Namespace) -> int:
    """Load the trial and the start (errors end here, before any server), then serve."""
    from etid.tune._etid import EtidError, open_backend

    if not 0 <= args.port <= 65535:
        raise EtidError(f"--port {args.port}: expected 0–65535")
    try:
        import bokeh  # noqa: F401
        import panel  # noqa: F401
    except ImportError as exc:
        raise EtidError(
            f"etid tune needs the browser-app libraries ({exc.name} is missing): "
            "pip install -e '.[tune]'"
        ) from None
    backend = open_backend(
        trial=args.trial,
        data=args.data,
        rig=args.rig,
        params=args.params,
        fit=args.fit,
        bounds=args.bounds,
        t_end=args.t_end,
        preset=args.preset,
        model=args.model,
        identify=args.identify,
        data_dir=args.data_dir,
    )
    from etid.tune.app import serve

    port = args.port or free_port()
    print(f"etid tune: {backend.describe()}", flush=True)
    print(f"etid tune: serving http://127.0.0.1:{port}/ (Ctrl-C to stop)", flush=True)
    serve(backend, port=port, show=not args.no_browser)
    return 0
