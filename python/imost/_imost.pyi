"""Type stubs of the Rust half of imost."""

from __future__ import annotations

import os
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, "os.PathLike[str]"]
Pose = Union[npt.NDArray[np.float64], Tuple[Sequence[float], Sequence[float]]]

class ImostError(Exception):
    """An error of imost (bad input, a bad config or walk, a failed run), with the
    message the CLI prints."""

class Session:
    """A live session of a variant for one camera and robot.

    ``config`` is a config file's path or its TOML text; ``rig`` a walk's ``walk.toml``
    (or a walk folder holding one): the camera's intrinsics and the base-from-camera and
    base-from-footprint transforms the footprints are projected with. ``events``, if
    given, receives the memory's events as JSON lines.
    """

    def __init__(self, config: str, *, rig: PathLike, events: Optional[PathLike] = None) -> None: ...
    @staticmethod
    def load(config: str, dir: PathLike, *, rig: PathLike) -> Session:
        """Resumes a session saved into ``dir`` by :meth:`save` with the same config."""
    def observe(self, image: npt.NDArray[np.uint8], pose: Pose, stamp: float) -> npt.NDArray[np.float32]:
        """Takes a frame: ``image`` (H, W, 3) uint8 RGB at the camera's size, ``pose`` the
        robot base in the world (a 4×4 matrix, or ``(t, q)`` with q as x, y, z, w), ``stamp``
        in seconds (never going backwards). Returns its traversability (H, W) float32 in
        [0, 1], predicted with what the learner knows now; the frame is learnt from once
        the robot has walked on. Bad input raises and changes nothing."""
    def predict(self, image: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        """The traversability of ``image`` (any size), learning nothing from it."""
    def confidence(self, image: npt.NDArray[np.uint8]) -> Optional[npt.NDArray[np.float32]]:
        """The confidence map of ``image``, or None when the config does not gate."""
    def flush(self) -> None:
        """Annotates every waiting frame with the footprints known now (a walk's end)."""
    def settle(self) -> None:
        """Waits until every frame handed on has been learnt from."""
    def save(self, dir: PathLike) -> None:
        """Saves memory, learner and optimiser, RNGs and counters into ``dir/checkpoint``
        after what was handed on is learnt; frames still waiting are not saved."""
    def clusters(self) -> List[Dict[str, object]]:
        """The memory's clusters: ``{"id": int, "nodes": [frame numbers]}``."""
    def last_annotation(self) -> Optional[Tuple[int, npt.NDArray[np.uint8], npt.NDArray[np.float64]]]:
        """The latest annotation: its frame number, its (H, W) mask (1 traversable, 0 not,
        2 unknown) and the (N, 2) pixels (x, y) of the footprints it grew from."""
    def counts(self) -> Tuple[int, int]:
        """(frames observed, frames handed on to be learnt from)."""
    def _report(self) -> str: ...

def _run(config: str, walk: str, out: str) -> str: ...
def _ablate(ablation: str, out: str, jobs: int = 1) -> str: ...
def render_walk(
    name: str, out: PathLike, width: int = 320, height: int = 240, frames_scale: float = 1.0, sensor_seed: int = 0
) -> None:
    """Renders the built-in walk ``name`` (``imost sim``) into the folder ``out``;
    ``sensor_seed`` draws another realisation of the sensor noise (0: the walk's own)."""
