"""Recorders (MCAP, rerun), the live frame codec, the readers and the fan-out."""

from __future__ import annotations

import functools
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from ._synthetic import SCENE_TOML, make_frame, make_info
from sph_service.engine.observer import Frame
from sph_service.observers.frame_codec import (
    HEADER_SIZE,
    decode_frame,
    decode_header,
    encode_frame,
    frame_size,
    run_id_hash,
)
from sph_service.observers.mcap_recorder import McapRecorder
from sph_service.observers.multi import Fanout
from sph_service.observers.recovery import read_mcap, read_rrd
from sph_service.observers.rerun_recorder import RerunRecorder, pressure_colors

N_FRAMES = 20
LOGS = [(0.0, "info", "run started"), (0.05, "warning", "neighbour list grew"), (0.1, "error", "x")]
METRICS = {"steps": 475, "wall_time_s": 1.25}
REPO = Path(__file__).resolve().parent.parent


def record(observer, info, n_frames=N_FRAMES, end=True):
    """Drive ``observer`` through a synthetic run; returns the frames it was given."""
    observer.on_start(info)
    frames = []
    for i in range(n_frames):
        frame = make_frame(info, i)
        frames.append(frame)
        observer.on_frame(frame)
        if i % 5 == 0 and i // 5 < len(LOGS):
            observer.on_log(*LOGS[i // 5])
    if end:
        observer.on_end("completed", METRICS)
    return frames


def assert_frames_equal(got: list[Frame], want: list[Frame], velocities=True):
    assert [f.step for f in got] == [f.step for f in want]
    for g, w in zip(got, want):
        assert g.time == pytest.approx(w.time, abs=1e-9)  # MCAP's integer ns log time: its resolution; measured 0
        np.testing.assert_array_equal(g.positions, w.positions)
        assert g.positions.dtype == np.float32 and g.positions.shape == w.positions.shape
        np.testing.assert_array_equal(g.pressure, w.pressure)
        np.testing.assert_array_equal(g.density, w.density)
        np.testing.assert_array_equal(g.ids, w.ids)
        if velocities:
            np.testing.assert_array_equal(g.velocities, w.velocities)
        else:
            assert g.velocities is None
        assert g.walls == w.walls


def assert_info(info: dict, run_info):
    assert info["dim"] == run_info.dim
    assert info["grain_diameter"] == run_info.grain_diameter
    assert tuple(info["walls"]) == run_info.walls
    np.testing.assert_array_equal(info["bottom_positions"], run_info.bottom_positions)
    assert info["scene_toml"] == SCENE_TOML
    assert tuple(info["pipeline"]) == run_info.pipeline


# ---------------------------------------------------------------------------- MCAP


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_mcap_file_holds_every_message(tmp_path, dim):
    info = make_info(dim)
    path = tmp_path / "run.mcap"
    frames = record(McapRecorder(path, flush_interval_s=0.0), info)

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.id: c.topic for c in summary.channels.values()}
        counts = {topics[cid]: n for cid, n in summary.statistics.channel_message_counts.items()}
        assert counts == {"/particles": N_FRAMES, "/scalars": N_FRAMES, "/log": len(LOGS),
                          "/bottom": 1, "/walls": 2, "/scene": 3}
        clouds = list(reader.iter_decoded_messages(topics=["/particles"]))
        assert len(clouds) == N_FRAMES
        for (_, _, message, cloud), frame in zip(clouds, frames):
            # @foxglove/schemas' PointCloud JSON schema requires pose.position (issue 18)
            assert cloud.pose.HasField("position") and cloud.pose.HasField("orientation")
            assert (cloud.pose.position.x, cloud.pose.position.y, cloud.pose.position.z) == (0, 0, 0)
            assert cloud.pose.orientation.w == 1.0
            assert message.log_time == message.publish_time == int(round(frame.time * 1e9))
            names = [fl.name for fl in cloud.fields]
            assert names[:7] == ["x", "y", "z", "pressure", "density", "speed", "id"]
            n_points = len(cloud.data) // cloud.point_stride
            assert n_points == info.n_particles
            points = np.frombuffer(cloud.data, dtype=np.float32).reshape(n_points, -1)
            np.testing.assert_array_equal(points[:, 0], frame.positions[:, 0])
            expected_y = frame.positions[:, 1] if dim > 1 else np.zeros(n_points, np.float32)
            np.testing.assert_array_equal(points[:, 1], expected_y)
            np.testing.assert_array_equal(points[:, 3], frame.pressure)
        scene = [a for a in reader.iter_attachments() if a.name == "scene.toml"]
        assert len(scene) == 1 and scene[0].data.decode() == info.scene_toml
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert json.loads(metadata["run_end"]["status"]) == "completed"
        assert json.loads(metadata["run_end"]["metrics"]) == METRICS
        assert json.loads(metadata["run_info"]["dim"]) == dim
        for schema, _, message in reader.iter_messages(topics=["/scalars", "/walls"]):
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
        updates = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/scene"])]
        bottom = [e for u in updates for e in u.entities if e.id == "bottom"]
        assert len(bottom) == 1 and len(bottom[0].spheres) == len(info.bottom_positions)
        centres = np.array([[s.pose.position.x, s.pose.position.y, s.pose.position.z] for s in bottom[0].spheres])
        # float32 room; measured 0
        np.testing.assert_allclose(centres[:, :dim], info.bottom_positions, rtol=0, atol=1e-6)
        assert all(s.size.x == pytest.approx(info.grain_diameter) for s in bottom[0].spheres)
        walls = [e for u in updates for e in u.entities if e.id == "walls"]
        assert [len(e.lines) for e in walls] == [len(info.walls), len(frames[-1].walls)]


@pytest.mark.parametrize("chunked", [True, False])
def test_read_mcap_recovers_the_run(tmp_path, chunked):
    info = make_info(3)
    path = tmp_path / "run.mcap"
    frames = record(McapRecorder(path, chunked=chunked), info)
    with open(path, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == 2 * N_FRAMES + 3 + 2 + 1 + 3
    rec = read_mcap(path)
    assert rec.complete and rec.stopped_reason is None
    assert rec.end == {"status": "completed", "metrics": METRICS}
    assert_info(rec.info, info)
    assert_frames_equal(rec.frames, frames)
    assert rec.frames[3].scalars == frames[3].scalars
    assert set(rec.scalars) == {"kinetic_energy", "max_pressure"}
    times, values = rec.scalars["kinetic_energy"]
    np.testing.assert_allclose(times, [f.time for f in frames])
    np.testing.assert_array_equal(values, [f.scalars["kinetic_energy"] for f in frames])
    assert [(t, lvl, msg) for t, lvl, msg in rec.logs] == [
        (0.0, "INFO", "run started"), (0.05, "WARNING", "neighbour list grew"), (0.1, "ERROR", "x")]


@pytest.mark.parametrize("suffix,recorder,reader", [
    (".mcap", McapRecorder, read_mcap), (".rrd", RerunRecorder, read_rrd)], ids=["mcap", "rrd"])
def test_recording_without_velocities(tmp_path, suffix, recorder, reader):
    info = make_info(2)
    path = tmp_path / f"run{suffix}"
    frames = record(recorder(path, record_velocities=False), info, n_frames=3)
    assert_frames_equal(reader(path).frames, frames, velocities=False)


# ---------------------------------------------------------------------------- rerun


def rerun_cli() -> str | None:
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else shutil.which("rerun")


def rerun_env(tmp_path: Path) -> dict:
    """Run the CLI with analytics off (CI=1) and HOME/XDG dirs inside tmp_path."""
    home = tmp_path / "home"
    return {**os.environ, "CI": "1", "HOME": str(home), "XDG_CONFIG_HOME": str(home / "config"),
            "XDG_DATA_HOME": str(home / "data"), "XDG_CACHE_HOME": str(home / "cache")}


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_rerun_recording_round_trip(tmp_path, dim):
    info = make_info(dim)
    path = tmp_path / "run.rrd"
    frames = record(RerunRecorder(path, flush_interval_s=0.0), info)
    rec = read_rrd(path)
    assert rec.complete, rec.stopped_reason
    assert len(rec.frames) == N_FRAMES
    np.testing.assert_array_equal(rec.frames[-1].positions, frames[-1].positions)
    assert_frames_equal(rec.frames, frames)
    assert_info(rec.info, info)
    assert rec.end == {"status": "completed", "metrics": METRICS}
    assert {k: len(v[1]) for k, v in rec.scalars.items()} == {
        "kinetic_energy": N_FRAMES, "max_pressure": N_FRAMES}
    np.testing.assert_array_equal(rec.scalars["max_pressure"][1],
                                  [f.scalars["max_pressure"] for f in frames])
    assert [lvl for _, lvl, _ in rec.logs] == ["INFO", "WARNING", "ERROR", "INFO"]
    assert rec.logs[-1][2] == "run ended: completed"


def test_rrd_verify(tmp_path):
    cli = rerun_cli()
    if cli is None:
        pytest.skip("the rerun CLI is not installed next to this interpreter or on PATH")
    path = tmp_path / "run.rrd"
    record(RerunRecorder(path), make_info(3))
    result = subprocess.run([cli, "rrd", "verify", str(path)], env=rerun_env(tmp_path),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr


def test_rerun_logs_copies_of_arrays(tmp_path):
    """A frame buffer mutated right after on_frame must not change the recording."""
    info = make_info(2)
    path = tmp_path / "run.rrd"
    recorder = RerunRecorder(path, flush_interval_s=60.0)
    recorder.on_start(info)
    originals = [make_frame(info, i) for i in range(3)]
    buffers = make_frame(info, 0)  # reused like an engine's output buffers
    for f in originals:
        for name in ("positions", "velocities", "density", "pressure", "ids"):
            getattr(buffers, name)[...] = getattr(f, name)
        recorder.on_frame(Frame(f.time, f.step, buffers.positions, buffers.velocities,
                                buffers.density, buffers.pressure, buffers.ids, f.scalars, f.walls))
    for name in ("positions", "velocities", "density", "pressure"):
        getattr(buffers, name)[...] = -1.0
    recorder.on_end("completed", {})
    assert_frames_equal(read_rrd(path).frames, originals)


def test_pressure_colormap_is_fixed_viridis():
    colors = pressure_colors(np.array([-5.0, 0.0, 50.0, 100.0, 200.0, np.nan]), 100.0)
    assert colors.dtype == np.uint8
    assert colors[0].tolist() == colors[1].tolist() == [68, 1, 84]  # viridis(0)
    assert colors[3].tolist() == colors[4].tolist() == [253, 231, 37]  # viridis(1)
    assert colors[2].tolist() == [33, 145, 140]  # viridis(0.5)
    assert colors[5].tolist() == [68, 1, 84]


# ---------------------------------------------------------------------------- rrd display


def _rrd_chunks(path):
    from rerun.chunk import RrdReader

    return list(RrdReader(str(path)).stream().to_chunks())


def test_rrd_is_compacted_at_the_end_and_reads_the_same(tmp_path):
    """Frame-by-frame logging leaves about one chunk per entity and frame; the compaction
    at on_end (rerun rrd optimize) must leave fewer chunks and the same frames."""
    info = make_info(2)
    raw, packed = tmp_path / "raw.rrd", tmp_path / "packed.rrd"
    frames = record(RerunRecorder(raw, flush_interval_s=0.0, compact=False), info)
    recorder = RerunRecorder(packed, flush_interval_s=0.0)
    record(recorder, info)
    assert recorder.compacted
    n_raw, n_packed = len(_rrd_chunks(raw)), len(_rrd_chunks(packed))
    assert n_raw >= N_FRAMES and n_packed < n_raw / 2, (n_raw, n_packed)
    rec = read_rrd(packed)
    assert rec.complete
    assert_frames_equal(rec.frames, frames)
    assert rec.end == {"status": "completed", "metrics": METRICS}


def test_rrd_shows_2d_with_gravity_down_and_ships_a_blueprint(tmp_path):
    """rerun's 2D space is y-down: each drawn entity carries a static scale (1, -1, 1), the
    recorded positions stay y-up; the file holds a blueprint (a second store)."""
    from rerun.chunk import RrdReader

    info = make_info(2)
    path = tmp_path / "run.rrd"
    frames = record(RerunRecorder(path, flush_interval_s=0.0), info)
    scales = {}
    for chunk in _rrd_chunks(path):
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith(":scale"):
                scales[chunk.entity_path.lstrip("/")] = batch.column(name).to_pylist()[0][0]
    assert {k: tuple(v) for k, v in scales.items()} == {e: (1.0, -1.0, 1.0) for e in ("particles", "bottom", "walls")}
    np.testing.assert_array_equal(read_rrd(path).frames[-1].positions, frames[-1].positions)
    assert len(RrdReader(str(path)).blueprints()) == 1, "no blueprint in the file"


def test_blueprint_plots_the_energy_and_runout_not_step_or_time():
    from sph_service.observers.rerun_recorder import PLOT_GROUPS

    plotted = [n for names in PLOT_GROUPS.values() for n in names]
    assert "kinetic_energy" in plotted and "runout" in plotted
    assert "step" not in plotted and "time" not in plotted
    assert len(plotted) == len(set(plotted))


def test_rrd_colour_range_is_the_columns_hydrostatic_pressure(tmp_path):
    """Colours run over 0 .. rho0 |g| H of the first frame: grains at that pressure are
    the top colour, grains at half of it the middle one, whatever later spikes reach."""
    from sph_service.observers._common import pressure_reference
    from sph_service.observers.rerun_recorder import pressure_colors

    toml = "[material]\ndensity = 2600.0\ngrain_diameter = 0.01\n[gravity]\ng = [0.0, -9.81]\n"
    pos = np.array([[0.0, 0.005], [0.0, 0.105]], np.float32)
    ref = pressure_reference(toml, pos)
    assert ref == pytest.approx(2600 * 9.81 * (0.1 + 0.01), rel=1e-6)  # rho0 |g| (H + d); float32 y: measured 2.9e-8
    assert pressure_reference("", pos) is None
    top, mid = pressure_colors(np.array([ref, 10 * ref]), ref), pressure_colors(np.array([ref / 2]), ref)
    assert (top[0] == top[1]).all() and not (mid[0] == top[0]).all()


# ---------------------------------------------------------------------------- truncation


def cut_copies(path: Path, tmp_path: Path, fractions=(0.3, 0.6, 0.9, 0.999)):
    data = path.read_bytes()
    for fraction in fractions:
        cut = tmp_path / f"cut{fraction}{path.suffix}"
        cut.write_bytes(data[: int(len(data) * fraction)])
        yield cut


@pytest.mark.parametrize("suffix,recorder,reader", [
    (".mcap", McapRecorder, read_mcap),
    (".mcap", functools.partial(McapRecorder, chunked=False), read_mcap),
    # a file cut while the run is still writing it: not yet compacted (that is at the end)
    (".rrd", functools.partial(RerunRecorder, compact=False), read_rrd),
], ids=["mcap", "mcap-unchunked", "rrd"])
def test_truncated_copies_yield_a_prefix(tmp_path, suffix, recorder, reader):
    info = make_info(2)
    path = tmp_path / f"run{suffix}"
    frames = record(recorder(path, flush_interval_s=0.0), info)
    counts = []
    for cut in cut_copies(path, tmp_path):
        rec = reader(cut)
        assert not rec.complete
        assert rec.stopped_reason
        assert_frames_equal(rec.frames, frames[: len(rec.frames)])
        counts.append(len(rec.frames))
    assert counts == sorted(counts) and 0 < counts[1] < N_FRAMES


# ---------------------------------------------------------------------------- crash safety

CRASH_CHILD = r"""
import sys
sys.path[:0] = [sys.argv[1], sys.argv[2]]
from _synthetic import make_frame, make_info
from sph_service.observers.mcap_recorder import McapRecorder
from sph_service.observers.multi import Fanout
from sph_service.observers.rerun_recorder import RerunRecorder

k = int(sys.argv[5])
info = make_info(3, n=200)
mcap = McapRecorder(sys.argv[3], flush_interval_s=0.002)
rrd = RerunRecorder(sys.argv[4], flush_interval_s=0.002)
fan = Fanout([mcap, rrd])
fan.on_start(info)
signalled = False
for i in range(k + 200):
    fan.on_frame(make_frame(info, i))
    if not signalled and min(mcap.flushed_frames, rrd.flushed_frames) >= k:
        print(mcap.flushed_frames, rrd.flushed_frames, flush=True)  # both files hold >= k
        signalled = True
assert not fan.errors, fan.errors
if not signalled:
    print("never flushed", flush=True)
sys.stdin.read()  # never returns: the parent kills this process
"""


def test_sigkill_keeps_flushed_frames(tmp_path):
    mcap_path, rrd_path = tmp_path / "crash.mcap", tmp_path / "crash.rrd"
    child = subprocess.Popen(
        [sys.executable, "-c", CRASH_CHILD, str(REPO), str(REPO / "tests"), str(mcap_path),
         str(rrd_path), "5"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        line = child.stdout.readline()  # blocks until the child reports a flush
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        _, err = child.communicate(timeout=30)
    assert child.returncode == -signal.SIGKILL
    assert line and line.split()[0].isdigit(), f"child said {line!r}; stderr:\n{err}"
    flushed_mcap, flushed_rrd = map(int, line.split())
    info = make_info(3, n=200)
    for rec, flushed in ((read_mcap(mcap_path), flushed_mcap), (read_rrd(rrd_path), flushed_rrd)):
        assert not rec.complete
        assert rec.stopped_reason
        assert len(rec.frames) >= flushed >= 5
        assert_frames_equal(rec.frames, [make_frame(info, i) for i in range(len(rec.frames))])
        assert rec.info["dim"] == 3 and rec.info["scene_toml"] == SCENE_TOML


# ---------------------------------------------------------------------------- frame codec


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_frame_codec_round_trip(dim):
    info = make_info(dim, n=37)
    frame = make_frame(info, 7)
    data = encode_frame(frame, run_id_hash(info.run_id))
    assert len(data) == frame_size(dim, 37) == HEADER_SIZE + 4 * 37 * (2 * dim + 3)
    got = decode_frame(data)
    assert (got.time, got.step) == (frame.time, frame.step)
    for name in ("positions", "velocities", "density", "pressure", "ids"):
        a, b = getattr(got, name), getattr(frame, name)
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    header = decode_header(data)
    assert header.run_id_hash == run_id_hash(info.run_id) and header.dim == dim
    assert decode_header(encode_frame(frame)).run_id_hash is None


def test_frame_layout_offsets():
    """The byte offsets documented in docs/frame_layout.md."""
    frame = Frame(time=1.5, step=7, positions=np.array([[1.0, 2.0]], np.float32),
                  velocities=np.array([[3.0, 4.0]], np.float32), density=np.array([5.0], np.float32),
                  pressure=np.array([6.0], np.float32), ids=np.array([9], np.int32))
    data = encode_frame(frame, 0x0102030405060708)
    assert data[:4] == b"SPHF"
    assert int.from_bytes(data[4:6], "little") == 1
    assert int.from_bytes(data[6:8], "little") == 2
    assert int.from_bytes(data[8:12], "little") == 1
    assert int.from_bytes(data[12:16], "little") == 1
    assert int.from_bytes(data[16:24], "little") == 7
    assert np.frombuffer(data[24:32], "<f8")[0] == 1.5
    assert data[32:40] == bytes([8, 7, 6, 5, 4, 3, 2, 1])
    np.testing.assert_array_equal(np.frombuffer(data[40:64], "<f4"), [1, 2, 3, 4, 5, 6])
    assert np.frombuffer(data[64:68], "<i4")[0] == 9


@pytest.mark.parametrize("mutate,reason", [
    (lambda b: b"SPHX" + b[4:], "magic"),
    (lambda b: b[:4] + (2).to_bytes(2, "little") + b[6:], "version"),
    (lambda b: b[:6] + (4).to_bytes(2, "little") + b[8:], "dim"),
    (lambda b: b[:8] + (11).to_bytes(4, "little") + b[12:], "size mismatch"),
    (lambda b: b[:12] + (2).to_bytes(4, "little") + b[16:], "flag"),
    (lambda b: b[:-1], "size mismatch"),
    (lambda b: b + b"\0", "size mismatch"),
    (lambda b: b[:20], "too short"),
])
def test_frame_codec_rejects_corrupt_input(mutate, reason):
    data = encode_frame(make_frame(make_info(2, n=10), 0))
    with pytest.raises(ValueError, match=reason):
        decode_frame(mutate(data))


def test_encode_rejects_inconsistent_arrays():
    frame = make_frame(make_info(2, n=10), 0)
    bad = Frame(frame.time, frame.step, frame.positions, frame.velocities, frame.density[:-1],
                frame.pressure, frame.ids)
    with pytest.raises(ValueError, match="density"):
        encode_frame(bad)


# ---------------------------------------------------------------------------- fan-out


class _Collect:
    def __init__(self):
        self.calls = []

    def on_start(self, info):
        self.calls.append("start")

    def on_frame(self, frame):
        self.calls.append(frame.step)

    def on_log(self, time, level, message):
        self.calls.append(message)

    def on_end(self, status, metrics):
        self.calls.append(status)


class _Broken(_Collect):
    def on_frame(self, frame):
        raise RuntimeError(f"disk full at step {frame.step}")


def test_fanout_isolates_a_failing_observer():
    broken, before, after = _Broken(), _Collect(), _Collect()
    fan = Fanout([before, broken, after])
    info = make_info(2, n=4)
    fan.on_start(info)
    for i in range(3):
        fan.on_frame(make_frame(info, i))
    fan.on_log(0.0, "info", "hi")
    fan.on_end("completed", {})
    expected = ["start", 0, 25, 50, "hi", "completed"]
    assert before.calls == after.calls == expected
    assert broken.calls == ["start", "hi", "completed"]
    assert len(fan.errors) == fan.error_count == 3
    assert fan.errors[0].observer is broken and fan.errors[0].method == "on_frame"
    assert "disk full at step 0" in str(fan.errors[0].exception)
