"""The four Rerun sinks of Rerun's examples as CLI flags (``--save/--spawn/--serve/--connect``),
without importing rerun: the ``grd-viz`` parser builds fast, and only a command that logs pays for
the import (:mod:`grd_viz.view.rerun_io` opens a sink)."""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass

DEFAULT_GRPC_PORT = 9876
DEFAULT_WEB_PORT = 9090


@dataclass
class Sink:
    """Where a recording goes. ``kind``: save | spawn | serve | connect | none."""

    kind: str
    path: str | None = None       # save
    url: str | None = None        # connect
    bind: str = "127.0.0.1"       # serve
    port: int = DEFAULT_GRPC_PORT  # serve / spawn: the gRPC port
    web_port: int = DEFAULT_WEB_PORT

    def describe(self) -> str:
        return {"save": f"saving to {self.path}", "spawn": f"viewer spawned on port {self.port}",
                "serve": f"serving on {self.bind}:{self.port} (web viewer on port {self.web_port})",
                "connect": f"streaming to {self.url}", "none": "no sink"}[self.kind]


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def add_sink_args(p: argparse.ArgumentParser, prefix: str = "", default_save: str | None = None) -> None:
    """``--save/--spawn/--serve/--connect`` (with ``prefix``, e.g. ``--rerun-save``), as Rerun's
    examples. ``default_save``: the file used when no sink is given on a machine without a display."""
    d = prefix.replace("-", "_")
    g = p.add_mutually_exclusive_group()
    g.add_argument(f"--{prefix}save", dest=f"{d}save", metavar="RRD",
                   help="write the recording to this .rrd file" + (f" (default here, with no display: {default_save})"
                                                                    if default_save else ""))
    g.add_argument(f"--{prefix}spawn", dest=f"{d}spawn", action="store_true",
                   help="spawn a Rerun viewer and stream to it")
    g.add_argument(f"--{prefix}serve", dest=f"{d}serve", action="store_true",
                   help="serve gRPC plus the web viewer (see --bind, --port, --web-port)")
    g.add_argument(f"--{prefix}connect", dest=f"{d}connect", nargs="?", metavar="URL",
                   const=f"rerun+http://127.0.0.1:{DEFAULT_GRPC_PORT}/proxy",
                   help=f"stream to a running viewer (default rerun+http://127.0.0.1:{DEFAULT_GRPC_PORT}/proxy)")
    if not any(a.dest == "bind" for a in p._actions):
        p.add_argument("--bind", default="127.0.0.1", help="address --serve binds to (default 127.0.0.1)")
        p.add_argument("--port", type=int, default=DEFAULT_GRPC_PORT, help="gRPC port of --serve / --spawn")
        p.add_argument("--web-port", type=int, default=DEFAULT_WEB_PORT, help="web viewer port of --serve")


def sink_from_args(args: argparse.Namespace, prefix: str = "", default_save: str | None = None) -> Sink:
    d = prefix.replace("-", "_")
    common = {"bind": args.bind, "port": args.port, "web_port": args.web_port}
    if getattr(args, f"{d}save"):
        return Sink("save", path=getattr(args, f"{d}save"), **common)
    if getattr(args, f"{d}spawn"):
        return Sink("spawn", **common)
    if getattr(args, f"{d}serve"):
        return Sink("serve", **common)
    if getattr(args, f"{d}connect"):
        return Sink("connect", url=getattr(args, f"{d}connect"), **common)
    if default_save is None:
        return Sink("none", **common)
    return Sink("spawn", **common) if has_display() else Sink("save", path=default_save, **common)
