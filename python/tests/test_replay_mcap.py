"""`examples/replay_mcap.py` on a ROS 2 MCAP recording written here from a tiny walk."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

from mcap_ros2.writer import Writer

from conftest import REPO, frames

TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
SEPARATOR = "=" * 80 + "\n"
IMAGE = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n"
    "uint8[] data\n" + SEPARATOR + "MSG: std_msgs/Header\n" + HEADER + SEPARATOR + "MSG: builtin_interfaces/Time\n" + TIME
)
POSE = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n" + SEPARATOR + "MSG: std_msgs/Header\n" + HEADER + SEPARATOR
    + "MSG: builtin_interfaces/Time\n" + TIME + SEPARATOR + "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\n"
    "geometry_msgs/Quaternion orientation\n" + SEPARATOR + "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    + SEPARATOR + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
)


def header(stamp: float) -> dict:
    sec = int(stamp)
    return {"stamp": {"sec": sec, "nanosec": int(round((stamp - sec) * 1e9))}, "frame_id": "camera"}


def test_the_example_replays_a_recording_into_overlays_and_a_saved_session(tmp_path: pathlib.Path, walk, config) -> None:
    recording = tmp_path / "walk.mcap"
    count = 0
    with open(recording, "wb") as file:
        writer = Writer(file)
        image_schema = writer.register_msgdef("sensor_msgs/msg/Image", IMAGE)
        pose_schema = writer.register_msgdef("geometry_msgs/msg/PoseStamped", POSE)
        for image, (t, q), stamp, _ in frames(walk, "train"):
            ns = int(stamp * 1e9) + 1_000_000  # a second after the epoch's 0 still
            pose = {
                "header": header(stamp),
                "pose": {"position": dict(zip("xyz", t)), "orientation": dict(zip("xyzw", q))},
            }
            writer.write_message("/robot/pose", pose_schema, pose, log_time=ns, publish_time=ns)
            height, width, _ = image.shape
            message = {
                "header": header(stamp),
                "height": height,
                "width": width,
                "encoding": "rgb8",
                "is_bigendian": 0,
                "step": width * 3,
                "data": image.tobytes(),
            }
            writer.write_message("/camera/image", image_schema, message, log_time=ns + 1, publish_time=ns + 1)
            count += 1
        writer.finish()

    out = tmp_path / "replay"
    example = REPO / "python" / "examples" / "replay_mcap.py"
    rrd = tmp_path / "replay.rrd"
    command = [sys.executable, str(example), str(recording), "--config", config, "--rig", str(walk), "--out", str(out)]
    command += ["--rerun", str(rrd)]
    finished = subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)
    assert finished.returncode == 0, finished.stderr
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["frames_observed"] == count and summary["frames_refused"] == 0
    assert summary["learning"]["train_frames"] == count
    assert summary["learning"]["nodes_offered"] > 0
    overlays = sorted(out.glob("overlay_*.png"))
    assert len(overlays) == summary["overlays"] == (count + 9) // 10
    assert (out / "session" / "checkpoint" / "state.json").is_file()

    # The visual log, read back with rerun's own reader: every entity, a row per frame.
    from rerun.chunk import RrdReader  # noqa: PLC0415

    store = RrdReader(rrd).store()
    entities = set(store.schema().entity_paths())
    for entity in ("/camera/image", "/camera/traversability", "/camera/annotation", "/camera/footprints",
                   "/memory/cluster", "/learner/loss"):
        assert entity in entities, (entity, entities)
    rows: dict = {}
    for chunk in store.stream().to_chunks():
        path = str(chunk.entity_path)
        rows[path] = rows.get(path, 0) + chunk.num_rows
    assert rows["/camera/image"] == rows["/camera/traversability"] == count
    assert 0 < rows["/camera/annotation"] <= count
