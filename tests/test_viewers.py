"""What a user sees in the viewers this project did not write: rerun's web viewer in a
real (headless) browser, Foxglove's live WebSocket protocol, ParaView's VTK files."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sph_service.engine.observer import Frame, RunInfo, Wall
from sph_service.observers.rerun_recorder import BOTTOM_COLOR, RerunRecorder, rerun_executable
from tests._net import free_port

REPO = Path(__file__).resolve().parent.parent
D = 0.02  # grain diameter [m] of the synthetic column


def column_run(n_cols: int = 10, n_rows: int = 12) -> tuple[RunInfo, list[Frame]]:
    """A grain column standing on a bottom row at y = 0 (y up), gravity -y: the bottom
    row must be drawn below the column."""
    x = (np.arange(n_cols) + 0.5) * D
    y = (np.arange(n_rows) + 1.0) * D
    pos = np.array([[a, b] for b in y for a in x], np.float32)
    bottom = np.array([[a, 0.0] for a in np.arange(0, 3 * n_cols) * D], np.float32)
    toml = f"[material]\ndensity = 2600.0\ngrain_diameter = {D}\n[gravity]\ng = [0.0, -9.81]\n"
    walls = (Wall(axis=0, position=0.0, side=1, y_min=0.0, y_max=0.4, name="left"),)
    info = RunInfo(run_id="column-2d", scene_name="column", dim=2, n_particles=len(pos), grain_diameter=D,
                   bottom_positions=bottom, walls=walls, domain_min=np.zeros(2, np.float32),
                   domain_max=np.array([0.6, 0.4], np.float32), scene_toml=toml, pipeline=("gravity",),
                   end_time=0.1)
    depth = (y.max() - pos[:, 1]).astype(np.float32)
    frames = [Frame(time=0.05 * i, step=i, positions=pos, velocities=np.zeros_like(pos),
                    density=np.full(len(pos), 2600, np.float32), pressure=2600 * 9.81 * depth,
                    ids=np.arange(len(pos), dtype=np.int32), scalars={"kinetic_energy": 0.0, "runout": 0.2},
                    walls=walls) for i in range(3)]
    return info, frames


def record_rrd(path: Path) -> Path:
    info, frames = column_run()
    rec = RerunRecorder(path, flush_interval_s=0.0)
    rec.on_start(info)
    for f in frames:
        rec.on_frame(f)
    rec.on_end("done", {})
    return path


# ---------------------------------------------------------------------------- rerun web viewer


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def _wait_port(port: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.1)  # polling a port that a child process opens
    return False


class Browser:
    """Headless Chromium driven over the DevTools protocol (websockets): load a page, take
    screenshots until one shows what is awaited (the viewer is WebAssembly and draws
    seconds after the page has loaded)."""

    def __init__(self, profile: Path, url: str, size=(1200, 900)):
        import urllib.request

        port = free_port()
        self.proc = subprocess.Popen(
            [_chromium(), "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--ignore-gpu-blocklist", f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
             f"--remote-debugging-port={port}", "--remote-allow-origins=*", url],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        assert _wait_port(port, 30), "chromium's DevTools port did not open"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            page = next(t for t in json.loads(r.read()) if t["type"] == "page")
        from websockets.sync.client import connect

        self._conn = connect(page["webSocketDebuggerUrl"], max_size=2**26, open_timeout=10)
        self.ws = self._conn.__enter__()
        self._id = 0

    def call(self, method: str, **params) -> dict:
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=60))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def screenshot(self) -> np.ndarray:
        import base64
        import io

        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(int)

    def close(self) -> None:
        self._conn.__exit__(None, None, None)
        self.proc.terminate()
        self.proc.wait(10)


def serve_rerun_web(rrd: Path, home: Path):
    """``rerun --serve-web FILE``: (process, viewer URL)."""
    web, grpc = free_port(), free_port()
    env = dict(os.environ, RERUN_ANALYTICS="0", HOME=str(home))
    server = subprocess.Popen([rerun_executable(), "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc),
                               str(rrd)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    assert _wait_port(web, 30) and _wait_port(grpc, 30), "rerun --serve-web did not come up"
    return server, f"http://127.0.0.1:{web}/?url=rerun%2Bhttp://127.0.0.1:{grpc}/proxy"


@pytest.mark.skipif(_chromium() is None, reason="no chromium on PATH (apt-get install chromium)")
@pytest.mark.skipif(rerun_executable() is None, reason="the rerun-sdk wheel ships no rerun executable")
def test_rerun_web_viewer_shows_the_bottom_row_below_the_column(tmp_path):
    from PIL import Image

    server, url = serve_rerun_web(record_rrd(tmp_path / "column.rrd"), tmp_path)
    browser = Browser(tmp_path / "chromium", url)
    try:
        deadline = time.monotonic() + 90
        while True:
            img = browser.screenshot()
            grey = (np.abs(img - np.array(BOTTOM_COLOR)).max(axis=2) <= 6)
            r, g, b = img[..., 0], img[..., 1], img[..., 2]
            # viridis' high end (the column's deepest grains) and its low end (the top layer)
            yellow = (r > 140) & (g > 160) & (b < 90)
            purple = (b > r) & (r > g) & (g < 40) & (r > 40)
            if min(grey.sum(), yellow.sum(), purple.sum()) > 50 or time.monotonic() > deadline:
                break
            time.sleep(1.0)  # the viewer is still loading: look again
    finally:
        browser.close()
        server.terminate()
        server.wait(10)
    png = tmp_path / "viewer.png"
    Image.fromarray(img.astype(np.uint8)).save(png)
    for name, mask in (("bottom row (grey)", grey), ("deep grains (yellow)", yellow), ("top grains (purple)", purple)):
        assert mask.sum() > 50, f"{name} not found in the screenshot ({png})"
    # only the part of the view right of the red left wall, from its top to just below its
    # lower end (the bottom row's centres): the viewer's own colours are elsewhere
    red = (img[..., 0] > 150) & (img[..., 1] < 90) & (img[..., 2] < 90)
    assert red.sum() > 50, f"the left wall (red) not found in the screenshot ({png})"
    wall_rows, wall_cols = np.nonzero(red)
    top, low, x0 = wall_rows.min(), wall_rows.max(), int(np.median(wall_cols))
    inside = np.zeros_like(grey)
    inside[top: low + (low - top) // 8, x0: x0 + (low - top)] = True
    rows = {name: np.nonzero(mask & inside)[0].mean() for name, mask in
            (("grey", grey), ("yellow", yellow), ("purple", purple))}
    # image rows grow downwards: the bottom row lowest, the top layer highest
    assert rows["grey"] > rows["yellow"] > rows["purple"], rows


# ---------------------------------------------------------------------------- ParaView (VTK)


def test_vtk_export_is_a_time_series_paraview_reads(tmp_path):
    """meshio reads back what `replay --export vtk` wrote: one .vtu per frame with the
    grains' pressure, density and speed, and a .pvd giving each file its time."""
    import xml.etree.ElementTree as ET

    import meshio

    from sph_service.clients.export import export_vtk
    from sph_service.observers.recovery import read_rrd

    info, frames = column_run()
    frames = [Frame(time=f.time, step=f.step, positions=f.positions, velocities=np.full_like(f.positions, 0.5 * i),
                    density=f.density, pressure=f.pressure, ids=f.ids, scalars=f.scalars, walls=f.walls)
              for i, f in enumerate(frames)]
    rrd = tmp_path / "run.rrd"
    rec = RerunRecorder(rrd, flush_interval_s=0.0)
    rec.on_start(info)
    for f in frames:
        rec.on_frame(f)
    rec.on_end("done", {})
    out = export_vtk(read_rrd(rrd), tmp_path / "vtk")
    tree = ET.parse(out.series)
    sets = tree.getroot().findall("./Collection/DataSet")
    assert [float(d.get("timestep")) for d in sets] == pytest.approx([f.time for f in frames])
    for d, frame in zip(sets, frames):
        mesh = meshio.read(out.series.parent / d.get("file"))
        np.testing.assert_allclose(mesh.points[:, :2], frame.positions, rtol=0, atol=0)
        assert (mesh.points[:, 2] == 0).all()
        # float32 fields: rtol about two float32 ulp (measured 0, and 1.7e-8 for the speed computed from them)
        np.testing.assert_allclose(mesh.point_data["pressure"], frame.pressure, rtol=1e-7)
        np.testing.assert_allclose(mesh.point_data["density"], frame.density, rtol=1e-7)
        # |v| of (0.5 i, 0.5 i): 0.5 i sqrt 2
        np.testing.assert_allclose(mesh.point_data["speed"], np.hypot(*frame.velocities.T), rtol=1e-6)
        assert mesh.cells[0].type == "vertex" and len(mesh.cells[0].data) == len(frame.positions)
    bottom = meshio.read(out.bottom)
    np.testing.assert_allclose(bottom.points[:, :2], info.bottom_positions)


def test_replay_export_vtk_from_the_command_line(tmp_path):
    rrd = record_rrd(tmp_path / "run.rrd")
    res = subprocess.run([sys.executable, "-m", "sph_service.cli", "replay", str(rrd), "--export", "vtk",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg"))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "out" / "column-2d.pvd").is_file() and len(list((tmp_path / "out").glob("frame_*.vtu"))) == 3
    res = subprocess.run([sys.executable, "-m", "sph_service.cli", "replay", str(rrd), "--export", "vtp", "x"],
                         capture_output=True, text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert res.returncode == 2 and "the export format is vtk" in res.stderr


# ---------------------------------------------------------------------------- Foxglove


def test_foxglove_websocket_serves_point_clouds_to_a_client(tmp_path):
    """The foxglove-sdk server of `watch --foxglove`, and a plain WebSocket client speaking
    the Foxglove WebSocket protocol (foxglove.sdk.v1): it sees the /particles channel,
    subscribes, and receives PointCloud frames whose points are the frame's grains."""
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from websockets.sync.client import connect

    from sph_service.clients.foxglove_live import FoxgloveLive

    info, frames = column_run()
    live = FoxgloveLive("127.0.0.1", 0)
    try:
        assert live.port > 0 and live.url.startswith("ws://127.0.0.1:")
        live.start(info)
        with connect(live.url, subprotocols=["foxglove.sdk.v1"], open_timeout=10, max_size=2**24) as ws:
            channels = {}
            deadline = time.monotonic() + 10
            while "/particles" not in channels or "/scene" not in channels:
                msg = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
                if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(msg)["channels"]})
            assert channels["/particles"]["schemaName"] == "foxglove.PointCloud"
            assert channels["/particles"]["encoding"] == "protobuf"
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": channels["/particles"]["id"]}, {"id": 2, "channelId": channels["/scene"]["id"]}]}))
            got: dict[int, list] = {1: [], 2: []}
            deadline = time.monotonic() + 20
            sent = 0
            while len(got[1]) < 2 and time.monotonic() < deadline:
                if sent < 10:  # the subscription reaches the server asynchronously: keep sending
                    live.show(frames[sent % len(frames)])
                    sent += 1
                try:
                    msg = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(msg, bytes) and msg[0] == 1:  # opcode 1: message data
                    sub_id = int.from_bytes(msg[1:5], "little")
                    got[sub_id].append(msg[13:])  # after subscription id (4) and log time (8)
        assert len(got[1]) >= 2, "no PointCloud frames received"
        cloud = PointCloud.FromString(got[1][-1])
        assert cloud.pose.HasField("position") and cloud.frame_id == "world"
        pts = np.frombuffer(cloud.data, np.float32).reshape(-1, cloud.point_stride // 4)
        np.testing.assert_array_equal(pts[:, :2], frames[0].positions)
        names = [f.name for f in cloud.fields]
        np.testing.assert_allclose(pts[:, names.index("pressure")], frames[0].pressure, rtol=1e-6)
        if got[2]:
            walls = [e for e in SceneUpdate.FromString(got[2][-1]).entities if e.id == "walls"]
            assert not walls or len(walls[0].lines) == len(info.walls)
    finally:
        live.stop()


def test_shipped_foxglove_layout_colours_by_pressure():
    layout = json.loads((REPO / "docs" / "foxglove" / "sph-collapse.json").read_text())
    panels = layout["configById"]
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    particles = three_d["topics"]["/particles"]
    assert particles["colorField"] == "pressure" and particles["colorMode"] == "colormap"
    assert particles["pointSize"] > 0 and particles["minValue"] == 0 and particles["maxValue"] > 0
    assert three_d["topics"]["/scene"]["visible"] is True
    plots = [v for k, v in panels.items() if k.startswith("Plot!")]
    paths = {p["value"] for v in plots for p in v["paths"]}
    assert {"/scalars.kinetic_energy", "/scalars.runout"} <= paths
