"""Fixtures of the Python tests: a tiny rendered walk and the shipped default variant."""

from __future__ import annotations

import csv
import pathlib

import numpy as np
import pytest

import imost

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def walk(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """The five-scene walk at 80×60 with a tenth of its frames (82 train frames)."""
    folder = tmp_path_factory.mktemp("walk") / "five-scenes"
    imost.render_walk("five-scenes", folder, width=80, height=60, frames_scale=0.1)
    return folder


@pytest.fixture(scope="session")
def config() -> str:
    return str(REPO / "configs" / "imost-embedded.toml")


def frames(walk: pathlib.Path, split: str):
    """(image (H, W, 3) uint8, 4×4 pose, stamp, mask or None) of the walk's `split` frames."""
    from PIL import Image  # noqa: PLC0415 (pillow is a test dependency only)

    with open(walk / "frames.csv", newline="", encoding="utf-8") as file:
        for row in csv.DictReader(file):
            if row["split"] != split:
                continue
            image = np.asarray(Image.open(walk / row["image"]).convert("RGB"))
            t = [float(row[k]) for k in ("tx", "ty", "tz")]
            q = [float(row[k]) for k in ("qx", "qy", "qz", "qw")]
            mask = np.asarray(Image.open(walk / row["mask"])) if row.get("mask") else None
            yield image, (t, q), float(row["timestamp_s"]), mask
