"""imost: continual self-supervised traversability learning for legged robots (IMOST).

A :class:`Session` takes a robot's frames and poses as they come and returns, for each,
the per-pixel traversability at the image's size. A frame is learnt from once the robot
has walked ``online.d_max_m`` past it (its footprints are then known), on threads of the
session's own: ``observe`` never waits for the learner. :func:`run` runs a variant on a
walk folder as ``imost run`` does; :func:`ablate` runs an ablation file as
``imost ablate`` does. Every error is an :class:`ImostError` carrying the CLI's message.
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, Union

from ._imost import ImostError, Session, _ablate, _run, render_walk

__all__ = ["ImostError", "Session", "ablate", "render_walk", "report", "run"]

PathLike = Union[str, "os.PathLike[str]"]


def run(config: str, walk: PathLike, out: PathLike) -> Dict[str, Any]:
    """Runs ``config`` (a path or TOML text) on the walk folder ``walk``, writing into
    ``out`` what ``imost run`` writes; returns ``metrics.json`` as a dict."""
    return json.loads(_run(str(config), os.fspath(walk), os.fspath(out)))


def ablate(ablation: PathLike, out: PathLike, jobs: int = 1) -> Dict[str, Any]:
    """Runs the ablation file ``ablation`` into ``out`` (``jobs`` runs at once, the numbers
    do not depend on it); returns its ``results.json`` (summary and runs) as a dict."""
    results = _ablate(os.fspath(ablation), os.fspath(out), jobs)
    with open(results, encoding="utf-8") as file:
        return json.load(file)


def report(session: Session) -> Dict[str, Any]:
    """The learning side's counters of ``session`` (frames, nodes, steps, last loss,
    frames supervised early or dropped), as a dict."""
    return json.loads(session._report())
