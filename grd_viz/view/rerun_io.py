"""Rerun plumbing shared by ``grd-viz replay`` and ``grd-viz train --rerun-*``: the four sinks of
Rerun's examples (save / spawn / serve / connect), with clear errors instead of hangs, and the
causal graph as GraphNodes / GraphEdges and as a drawing. Only this module, :mod:`grd_viz.view.live` and
:mod:`grd_viz.view.replay` import rerun.
"""

from __future__ import annotations

import atexit
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlparse

import networkx as nx
import rerun as rr

from grd_viz.errors import GrdVizError
from grd_viz.process import die_with_parent, interrupted
from grd_viz.store.atomic import check_output
from grd_viz.view.graph import node_positions
from grd_viz.view.sinks import Sink, has_display
from grd_viz.view.style import DYNAMICS_EDGE, KIND_STYLE, REDISTRIBUTED, REWARD_PARENT_COLOR, edge_look, rgb

GRAPH_SCALE = 120.0  # graph-view units per time slice / row


def _answers(host: str, port: int, timeout: float = 2.0) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def _wait_listening(host: str, port: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if _answers(host, port, 0.5):
            return True
        time.sleep(0.1)
    return False


def _rerun_binary() -> str:
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    exe = shutil.which("rerun")
    if exe is None:
        raise GrdVizError("the Rerun viewer binary is not installed (pip install rerun-sdk); use --save instead")
    return exe


_SERVERS: list[subprocess.Popen] = []  # servers this process started: stopped at exit whatever the path


def _stop_servers() -> None:
    for server in _SERVERS:
        if server.poll() is None:
            server.terminate()
            try:
                server.wait(5)
            except subprocess.TimeoutExpired:
                server.kill()


atexit.register(_stop_servers)


class Opened:
    """An open sink; ``close()`` flushes (bounded) and stops a server grd-viz started."""

    def __init__(self, rec: rr.RecordingStream, sink: Sink, server: subprocess.Popen | None = None,
                 viewer_url: str | None = None):
        self.rec, self.sink, self.server, self.viewer_url = rec, sink, server, viewer_url

    def flush(self, timeout: float = 10.0) -> None:
        self.rec.flush(timeout_sec=timeout)

    def close(self, timeout: float = 10.0) -> str | None:
        """Flush and disconnect; returns an error text if the flush failed (the data may be lost)."""
        err = None
        try:
            self.rec.flush(timeout_sec=timeout)
        except RuntimeError as e:
            err = str(e).splitlines()[0]
        self.rec.disconnect()
        return err

    def stop_server(self) -> None:
        if self.server is not None and self.server.poll() is None:
            self.server.terminate()
            try:
                self.server.wait(5)
            except subprocess.TimeoutExpired:
                self.server.kill()


def recording(application_id: str) -> rr.RecordingStream:
    """A new recording stream (the commands that log never import rerun themselves)."""
    return rr.RecordingStream(application_id)


def open_sink(rec: rr.RecordingStream, sink: Sink, blueprint=None) -> Opened:
    """Attach ``rec`` to ``sink``; every failure a one-line GrdVizError (never a hang)."""
    if sink.kind == "save":
        path = Path(sink.path)
        if path.suffix.lower() != ".rrd":
            raise GrdVizError(f"{path}: a Rerun recording is written as .rrd")
        check_output(path, "--save")
        try:
            rec.save(path, default_blueprint=blueprint)
        except (RuntimeError, OSError) as e:
            raise GrdVizError(f"--save {path}: cannot be written ({str(e).splitlines()[0] if str(e) else e})") from None
        return Opened(rec, sink)
    if sink.kind == "connect":
        u = urlparse(sink.url.replace("rerun+", "", 1))
        if u.scheme not in ("http", "https") or not u.hostname:
            raise GrdVizError(f"--connect {sink.url!r} is not a Rerun URL like rerun+http://127.0.0.1:9876/proxy")
        port = u.port or (443 if u.scheme == "https" else 80)
        if not _answers(u.hostname, port):
            raise GrdVizError(f"nothing answers at {sink.url}: start a viewer there (`rerun`), or use --save")
        rec.connect_grpc(sink.url, default_blueprint=blueprint)
        return Opened(rec, sink)
    if sink.kind == "spawn":
        if not has_display():
            raise GrdVizError("no display to spawn a viewer on: use --save FILE.rrd, --serve or --connect")
        rec.spawn(port=sink.port, default_blueprint=blueprint)
        return Opened(rec, sink)
    if sink.kind == "serve":
        for port in (sink.port, sink.web_port):
            if _answers(sink.bind if sink.bind not in ("0.0.0.0", "::") else "127.0.0.1", port, 0.5):
                raise GrdVizError(f"port {port} on {sink.bind} is in use: pick others with --port / --web-port")
        # Rerun's own serve_grpc binds every interface; its CLI honours --bind, so run that.
        # its own session: a Ctrl-C meant for grd-viz does not reach it; grd-viz's exit stops it, and
        # its death by any signal (kill -9 included) too
        server = subprocess.Popen([_rerun_binary(), "--serve-web", "--bind", sink.bind, "--port", str(sink.port),
                                   "--web-viewer-port", str(sink.web_port)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                                  preexec_fn=die_with_parent)
        _SERVERS.append(server)
        host = "127.0.0.1" if sink.bind in ("0.0.0.0", "::") else sink.bind
        if not _wait_listening(host, sink.port, 20.0):
            server.kill()
            raise GrdVizError(f"the Rerun server did not start on {sink.bind}:{sink.port}")
        url = f"rerun+http://{host}:{sink.port}/proxy"
        rec.connect_grpc(url, default_blueprint=blueprint)
        viewer = f"http://{host}:{sink.web_port}/?url={url.replace(':', '%3A').replace('/', '%2F')}"
        return Opened(rec, sink, server, viewer)
    raise GrdVizError(f"unknown sink {sink.kind!r}")


def wait_while_serving(opened: Opened) -> None:
    """After a job with --serve: keep the server up for the viewer until Ctrl-C (Rerun's convention)."""
    if opened.server is None:
        return
    print(f"serving the recording at {opened.viewer_url}  (Ctrl-C to stop)", file=sys.stderr)
    try:
        while opened.server.poll() is None and not interrupted():
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        opened.stop_server()


# ---------------------------------------------------------------------------------------- graph
def graph_archetypes(g: nx.DiGraph) -> tuple[rr.GraphNodes, rr.GraphEdges]:
    """A causal graph (grd_viz.view.graph) as Rerun's GraphNodes / GraphEdges, positions pinned in
    time-slice columns (state rows, then actions, then the reward), as in the plotly DAG."""
    pos = node_positions(g)
    ids = list(g.nodes)
    nodes = rr.GraphNodes(
        node_ids=ids,
        labels=[f"{g.nodes[n]['label']} @t{g.nodes[n]['slice']}" if g.nodes[n]["kind"] != "return" else "R"
                for n in ids],
        positions=[(pos[n][0] * GRAPH_SCALE * 3, -pos[n][1] * GRAPH_SCALE / 3) for n in ids],
        colors=[_node_color(g.nodes[n], outline=False) for n in ids],
        radii=[6.0 if g.nodes[n].get("reward_parent") or g.nodes[n].get("compact") else 4.0 for n in ids],
        show_labels=True,
    )
    edges = rr.GraphEdges(edges=[(u, v) for u, v in g.edges], graph_type="directed")
    return nodes, edges


def _node_color(d: dict, outline: bool = True) -> tuple[int, int, int]:
    """A node's colour: its kind's, or a reward parent's orange where the drawing has no outlines."""
    if outline and d.get("reward_parent"):
        return rgb(REWARD_PARENT_COLOR)
    return rgb(KIND_STYLE[d["kind"]]["color"])


GRAPH_X, GRAPH_Y = 520.0, 64.0  # drawing units per time slice / row: a label (screen pixels) fits its row


def log_graph(rec: rr.RecordingStream, path: str, g: nx.DiGraph, static: bool = False) -> None:
    """The causal graph twice: ``path`` as GraphNodes / GraphEdges (the structure, for queries)
    and ``path_view`` as a drawing (Points2D and Arrows2D) in the plotly DAG's layout, since
    Rerun's graph view gives every edge the same grey: arrows coloured (red into r, grey for the
    dynamics) and sized by the evidence of a reward edge (else by P(edge)), reward parents orange,
    labels in the first slice's column."""
    nodes, edges = graph_archetypes(g)
    rec.log(path, nodes, edges, static=static)
    pos = node_positions(g)
    xy = {n: (pos[n][0] * GRAPH_X, -pos[n][1] * GRAPH_Y) for n in g.nodes}
    ns = list(g.nodes)
    rec.log(f"{path}_view/nodes", rr.Points2D(
        [xy[n] for n in ns], labels=[g.nodes[n]["label"] for n in ns], show_labels=False,
        colors=[_node_color(g.nodes[n]) for n in ns],
        radii=[7.0 if g.nodes[n].get("reward_parent") else 5.0 for n in ns]), static=static)
    # labels beside the first slice's column (left of their nodes, as in the plotly DAG) and under r
    # labels left of the first column and right of the last one (past its reward's fan), r's under it
    last = g.graph.get("slices", 1) - 1
    labelled = [n for n, d in g.nodes(data=True) if d["slice"] in (0, last) or d["kind"] in ("reward", "return")]

    def label_at(n):
        d = g.nodes[n]
        if d["kind"] not in ("state", "action"):
            return xy[n][0], xy[n][1] + 1.6 * GRAPH_Y
        if d["slice"] == 0:
            return xy[n][0] - 0.3 * GRAPH_X, xy[n][1]
        return xy[n][0] + 0.75 * GRAPH_X, xy[n][1]

    at = [label_at(n) for n in labelled]
    rec.log(f"{path}_view/labelled", rr.Points2D(
        at, labels=[g.nodes[n]["label"] for n in labelled], show_labels=True, radii=0.1,
        colors=[_node_color(g.nodes[n]) for n in labelled]), static=static)
    origins, vectors, colors, radii = [], [], [], []
    for u, v, d in g.edges(data=True):
        (x0, y0), (x1, y1) = xy[u], xy[v]
        dx, dy = x1 - x0, y1 - y0
        shrink = max(1.0 - 9.0 / max((dx * dx + dy * dy) ** 0.5, 1e-6), 0.0)  # stop short of the node
        origins.append((x0, y0)), vectors.append((dx * shrink, dy * shrink))  # Arrows2D: a head at the end
        width, opacity = edge_look(d)  # a reward edge by its evidence, where it has one
        alpha = int(255 * opacity * (0.45 if d["lag"] else 1.0))
        colors.append((*rgb(DYNAMICS_EDGE if d["lag"] else REDISTRIBUTED), alpha))
        radii.append(0.6 * width)  # wide enough that the arrowhead shows
    rec.log(f"{path}_view/edges", rr.Arrows2D(origins=origins, vectors=vectors, colors=colors, radii=radii),
            static=static)
