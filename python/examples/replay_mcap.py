"""Replays a ROS 2 MCAP recording through an imost session and writes overlays.

Every camera image (``sensor_msgs/msg/Image``, rgb8 or bgr8) is observed with the
robot's latest pose (``geometry_msgs/msg/PoseStamped``, the base in the world) at the
image's stamp; every ``--every``-th prediction is drawn over its image into ``--out``.
At the end the frames still waiting for their footprints are learnt from, the session
is saved into ``--out/session`` and a summary is printed as JSON. With ``--rerun
FILE.rrd`` the stream is also logged for rerun's viewer (``pip install rerun-sdk``), on
the timelines ``frame`` and ``stamp``: the image and its prediction at each frame; the
annotation, its footprints and the memory's cluster of the new node at the frame they
belong to, once it is learnt from; and the learner's last loss.

    python replay_mcap.py recording.mcap --config configs/imost-embedded.toml \\
        --rig walk.toml --out replay

Needs ``pip install mcap mcap-ros2-support pillow`` beside ``pip install ./python``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from PIL import Image

import imost


def stamp_of(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def rgb_of(message) -> np.ndarray:
    """The (H, W, 3) uint8 RGB array of a sensor_msgs/msg/Image."""
    if message.encoding not in ("rgb8", "bgr8"):
        raise ValueError(f"image encoding {message.encoding!r}: this example reads rgb8 and bgr8")
    rows = np.frombuffer(bytes(message.data), dtype=np.uint8).reshape(message.height, message.step)
    pixels = rows[:, : message.width * 3].reshape(message.height, message.width, 3)
    return np.ascontiguousarray(pixels[:, :, ::-1] if message.encoding == "bgr8" else pixels)


def overlay(image: np.ndarray, traversability: np.ndarray) -> Image.Image:
    """The image with traversable pixels tinted green and the rest red, by the score."""
    tint = np.zeros_like(image, dtype=np.float32)
    tint[..., 1] = 255.0 * traversability
    tint[..., 0] = 255.0 * (1.0 - traversability)
    blended = 0.55 * image.astype(np.float32) + 0.45 * tint
    return Image.fromarray(np.clip(blended, 0, 255).astype(np.uint8))


class VisualLog:
    """The stream as a rerun recording (entities under ``camera/``, ``memory/``, ``learner/``)."""

    def __init__(self, path: pathlib.Path) -> None:
        import rerun as rr  # noqa: PLC0415 (rerun-sdk is needed only with --rerun)

        self.rr = rr
        rr.init("imost", spawn=False)
        rr.save(str(path))
        self.logged = None

    def frame(self, session, index: int, stamp: float, image: np.ndarray, traversability: np.ndarray) -> None:
        rr = self.rr
        rr.set_time("frame", sequence=index)
        rr.set_time("stamp", duration=stamp)
        rr.log("camera/image", rr.Image(image))
        rr.log("camera/traversability", rr.Image(traversability))
        loss = imost.report(session)["final_loss"]
        if loss is not None:
            rr.log("learner/loss", rr.Scalars(loss))
        self.annotation(session)

    def annotation(self, session) -> None:
        """The latest annotation, at its own frame, if not logged yet."""
        latest = session.last_annotation()
        if latest is None or latest[0] == self.logged:
            return
        rr = self.rr
        frame, mask, footprints = latest
        rr.set_time("frame", sequence=frame)
        rr.log("camera/annotation", rr.SegmentationImage(mask))
        rr.log("camera/footprints", rr.Points2D(footprints, radii=1.0))
        cluster = next((c["id"] for c in session.clusters() if frame in c["nodes"]), None)
        if cluster is not None:
            rr.log("memory/cluster", rr.Scalars(float(cluster)))
        self.logged = frame


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recording", type=pathlib.Path)
    parser.add_argument("--config", required=True, help="a variant's TOML file")
    parser.add_argument("--rig", required=True, type=pathlib.Path, help="walk.toml with the camera and robot")
    parser.add_argument("--out", required=True, type=pathlib.Path)
    parser.add_argument("--image-topic", default="/camera/image")
    parser.add_argument("--pose-topic", default="/robot/pose")
    parser.add_argument("--every", type=int, default=10, help="draw every n-th prediction")
    parser.add_argument("--rerun", type=pathlib.Path, help="also log the stream into this .rrd file")
    args = parser.parse_args(argv)

    args.out.mkdir(parents=True, exist_ok=True)
    session = imost.Session(args.config, rig=args.rig)
    log = VisualLog(args.rerun) if args.rerun else None
    pose = None
    observed = refused = drawn = 0
    seconds = 0.0
    with open(args.recording, "rb") as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory()])
        for _, channel, _, message in reader.iter_decoded_messages(topics=[args.image_topic, args.pose_topic]):
            if channel.topic == args.pose_topic:
                p = message.pose
                pose = ([p.position.x, p.position.y, p.position.z],
                        [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w])
                continue
            if pose is None:
                continue  # no pose yet: the image cannot be placed on the trajectory
            image = rgb_of(message)
            started = time.perf_counter()
            try:
                traversability = session.observe(image, pose, stamp_of(message.header))
            except imost.ImostError as error:
                refused += 1
                print(f"frame refused: {error}", file=sys.stderr)
                continue
            seconds += time.perf_counter() - started
            if log is not None:
                log.frame(session, observed, stamp_of(message.header), image, traversability)
            if observed % args.every == 0:
                overlay(image, traversability).save(args.out / f"overlay_{observed:06d}.png")
                drawn += 1
            observed += 1
    session.flush()
    session.settle()
    if log is not None:
        log.annotation(session)
    session.save(args.out / "session")
    summary = {
        "frames_observed": observed,
        "frames_refused": refused,
        "overlays": drawn,
        "observe_ms_mean": 1e3 * seconds / max(observed, 1),
        "clusters": len(session.clusters()),
        "learning": imost.report(session),
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
