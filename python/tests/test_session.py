"""The Python session: the same test IoU as `imost run` on the same walk, bad input
refused frame by frame while the session goes on, a save resumed, and the runners."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

import imost

from conftest import frames


def iou(predictions, masks) -> float:
    """IoU of the traversable class over every labelled pixel (255 / 0; 128 unknown)."""
    tp = fp = fn = 0
    for scores, mask in zip(predictions, masks):
        called, labelled = scores >= 0.5, mask != 128
        truth = mask == 255
        tp += int(np.sum(called & truth & labelled))
        fp += int(np.sum(called & ~truth & labelled))
        fn += int(np.sum(~called & truth & labelled))
    return tp / (tp + fp + fn)


def test_a_session_reaches_the_run_s_test_iou(tmp_path: pathlib.Path, walk: pathlib.Path, config: str) -> None:
    report = imost.run(config, walk, tmp_path / "run")
    session = imost.Session(config, rig=walk)
    for image, pose, stamp, _ in frames(walk, "train"):
        scores = session.observe(image, pose, stamp)
        assert scores.shape == image.shape[:2] and scores.dtype == np.float32
        assert float(scores.min()) >= 0.0 and float(scores.max()) <= 1.0
    observed, handed_on = session.counts()
    assert handed_on < observed  # the last frames wait for footprints
    session.flush()
    session.settle()
    counters = imost.report(session)
    assert counters["nodes_offered"] == report["stream"]["nodes_offered"]
    assert counters["learner_steps"] == report["stream"]["learner_steps"]
    tests = list(frames(walk, "test"))
    ours = iou([session.predict(image) for image, *_ in tests], [mask for *_, mask in tests])
    assert abs(ours - report["overall"]["iou"]) < 0.01, (ours, report["overall"]["iou"])
    clusters = session.clusters()
    assert sum(len(c["nodes"]) for c in clusters) == report["memory"]["nodes"]
    frame, annotation, footprints = session.last_annotation()
    assert frame == observed - 1 and annotation.shape == tests[0][0].shape[:2]
    assert set(np.unique(annotation)) <= {0, 1, 2}
    assert footprints.ndim == 2 and footprints.shape[1] == 2

    # Saved and resumed: the same predictions.
    session.save(tmp_path / "saved")
    resumed = imost.Session.load(config, tmp_path / "saved", rig=walk)
    image = tests[0][0]
    np.testing.assert_array_equal(resumed.predict(image), session.predict(image))


def test_bad_input_raises_a_clear_error_and_the_session_goes_on(walk: pathlib.Path, config: str) -> None:
    session = imost.Session(config, rig=walk / "walk.toml")
    train = frames(walk, "train")
    image, pose, stamp, _ = next(train)
    session.observe(image, pose, stamp)
    with pytest.raises(TypeError):
        session.observe(image.astype(np.float32), pose, stamp)
    with pytest.raises(imost.ImostError, match="image"):
        session.observe(image[:, :-1], pose, stamp)
    with pytest.raises(imost.ImostError, match=r"\(H, W, 3\)"):
        session.observe(np.ascontiguousarray(image[:, :, :2]), pose, stamp)
    with pytest.raises(imost.ImostError, match="finite"):
        session.observe(image, ([float("nan"), 0.0, 0.0], pose[1]), stamp)
    with pytest.raises(imost.ImostError, match="unit norm"):
        session.observe(image, (pose[0], [0.0, 0.0, 0.0, 2.0]), stamp)
    with pytest.raises(imost.ImostError, match="rotation"):
        session.observe(image, np.diag([2.0, 1.0, 1.0, 1.0]), stamp)
    with pytest.raises(imost.ImostError, match="stamps go backwards"):
        session.observe(image, pose, stamp - 1.0)
    # The session goes on: the next good frame is taken, and a 4×4 pose is as good as (t, q).
    image, (t, q), stamp, _ = next(train)
    x, y, z, w = q
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = rotation, t
    assert session.observe(image, matrix, stamp).shape == image.shape[:2]
    assert session.counts()[0] == 2


def test_a_bad_config_names_its_key(walk: pathlib.Path, config: str) -> None:
    text = pathlib.Path(config).read_text(encoding="utf-8").replace("[online]", "[online]\nstep_per_frame = 3", 1)
    with pytest.raises(imost.ImostError, match="step_per_frame"):
        imost.Session(text, rig=walk)
    with pytest.raises(imost.ImostError, match="no such config file"):
        imost.Session("missing.toml", rig=walk)
    with pytest.raises(imost.ImostError, match="walk.toml"):
        imost.Session(config, rig=walk / "nothing-here")


def test_ablate_returns_its_results(tmp_path: pathlib.Path, walk: pathlib.Path) -> None:
    repo = pathlib.Path(__file__).resolve().parents[2]
    variant = (repo / "configs" / "wvn-fifo.toml").read_text(encoding="utf-8")
    (tmp_path / "fast.toml").write_text(variant.replace("steps_per_frame = 2", "steps_per_frame = 1"), encoding="utf-8")
    ablation = tmp_path / "tiny.toml"
    ablation.write_text(
        f'name = "tiny"\nseeds = [0]\n[walk]\npath = "{walk}"\n[[variant]]\nconfig = "fast.toml"\n',
        encoding="utf-8",
    )
    results = imost.ablate(ablation, tmp_path / "out")
    assert json.loads(json.dumps(results))  # plain JSON all the way down
    assert (tmp_path / "out" / "report.md").is_file()


def test_render_walk_draws_another_sensor_noise_over_the_same_walk(tmp_path: pathlib.Path, walk: pathlib.Path) -> None:
    imost.render_walk("five-scenes", tmp_path / "other", width=80, height=60, frames_scale=0.1, sensor_seed=1)
    own, other = list(frames(walk, "train")), list(frames(tmp_path / "other", "train"))
    assert len(own) == len(other)
    for (image, pose, stamp, mask), (image_1, pose_1, stamp_1, mask_1) in zip(own, other):
        assert (pose, stamp) == (pose_1, stamp_1)
        np.testing.assert_array_equal(mask, mask_1)
        gap = np.abs(image.astype(np.int16) - image_1.astype(np.int16))
        assert 0.3 < float(gap.mean()) < 6.0  # the noise redrawn, nothing else
    assert 'name = "five-scenes+sensor-1"' in (tmp_path / "other" / "walk.toml").read_text(encoding="utf-8")
