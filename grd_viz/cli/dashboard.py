"""``grd-viz dashboard``: the Streamlit app on a folder of checkpoints."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grd_viz.cli.common import add_env_module_flag
from grd_viz.errors import GrdVizError


def add_parser(sub) -> None:
    p = sub.add_parser("dashboard", help="browse the learned graphs of a folder of checkpoints (Streamlit)",
                       description="Start the Streamlit dashboard on a folder of checkpoints.")
    p.add_argument("folder", nargs="?", default=None, help="folder searched recursively for checkpoints "
                   "(default: the shipped models/)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8501, help="port (default 8501)")
    p.add_argument("--any-folder", action="store_true", help="let the sidebar open folders outside FOLDER "
                   "(by default a visitor can browse FOLDER and what lies under it, nothing else)")
    add_env_module_flag(p)


def run(args: argparse.Namespace) -> int:
    import os
    import subprocess

    from grd_viz.store.shipped import (
        APP_DIR,
        DASHBOARD_ANY_FOLDER,
        DASHBOARD_ENV_MODULES,
        DASHBOARD_FOLDER,
        MODELS_DIR,
    )

    app = APP_DIR / "dashboard.py"
    if not app.exists():
        raise GrdVizError(f"the dashboard app is missing from this install ({app}): reinstall grd-viz")
    folder = Path(args.folder) if args.folder else MODELS_DIR
    if not folder.is_dir():
        raise GrdVizError(f"{folder}: no such folder (pass the folder that holds your checkpoints)")
    if not 0 < args.port < 65536:
        raise GrdVizError(f"--port must be in 1..65535 (got {args.port})")
    _check_port_free(args.host, args.port)
    env = {**os.environ, DASHBOARD_FOLDER: str(folder.resolve()), DASHBOARD_ENV_MODULES: ",".join(args.env_module),
           DASHBOARD_ANY_FOLDER: "1" if args.any_folder else ""}
    # -P: the working folder is not put on the import path (a run folder's .py files never shadow a module)
    cmd = [sys.executable, "-P", "-m", "streamlit", "run", str(app), "--server.address", args.host,
           "--server.port", str(args.port), "--server.headless", "true", "--browser.gatherUsageStats", "false",
           "--client.toolbarMode", "minimal"]
    print(f"grd-viz: dashboard on http://{args.host}:{args.port} for {folder} (Ctrl-C to stop)", file=sys.stderr)
    sys.stderr.flush()
    if os.name == "posix":  # become the server: a signal to this process reaches Streamlit itself
        os.execve(sys.executable, cmd, env)
    try:
        return subprocess.call(cmd, env=env)
    except KeyboardInterrupt:
        return 0


def _check_port_free(host: str, port: int) -> None:
    """Refuse, before anything claims to serve, a port that is in use or that this user may not bind."""
    import errno
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise GrdVizError(f"--host {host}: not an address of this machine ({e.strerror})") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as e:
            why = {errno.EADDRINUSE: "is in use", errno.EACCES: "may not be bound by this user (ports below 1024 "
                   "need root)", errno.EADDRNOTAVAIL: "is not on an address of this machine"}.get(e.errno, e.strerror)
            raise GrdVizError(f"--port {port} on {host} {why}: pick another with --port") from None
