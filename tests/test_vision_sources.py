"""Frame sources: a video written with OpenCV is read back through the tracker."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from castopt.errors import ParameterError
from castopt.vision import (
    CameraModel,
    CameraSource,
    Renderer,
    SyntheticSource,
    Tracker,
    TrackerConfig,
    VideoFileSource,
    random_targets,
    write_video,
)


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CameraModel())


def test_synthetic_source_yields_timestamped_frames(renderer: Renderer) -> None:
    src = SyntheticSource(renderer, lambda t: (1.0 + t, 1.0), n_frames=5, fps=16.0, t0=2.0)
    items = list(src)
    assert [t for t, _ in items] == pytest.approx([2.0 + k / 16 for k in range(5)])
    assert all(f.shape == (480, 640, 3) and f.dtype == np.uint8 for _, f in items)
    assert not np.array_equal(items[0][1], items[1][1])


# MJPG's 4:2:0 chroma blocks make small discs measure roundness ~0.92: accept down to 0.85
@pytest.mark.parametrize(("codec", "bound", "min_roundness"),
                         [("FFV1", 1e-3, 0.93), ("MJPG", 3e-3, 0.85)])
def test_video_round_trip_through_the_tracker(tmp_path: Path, renderer: Renderer, codec: str,
                                              bound: float, min_roundness: float) -> None:
    targets = random_targets(12, seed=5)
    path = tmp_path / f"throw_{codec}.avi"
    n = write_video(path, (renderer.render(p, seed=k) for k, p in enumerate(targets)), fps=16.0,
                    codec=codec)
    assert n == len(targets)
    tracker = Tracker(camera=renderer.camera, config=TrackerConfig(min_roundness=min_roundness))
    with VideoFileSource(path) as source:
        results = [tracker.process(frame, t) for t, frame in source]
    assert len(results) == len(targets)
    assert [r.timestamp for r in results] == pytest.approx([k / 16 for k in range(n)])
    assert all(r.ok for r in results)
    errs = [np.hypot(*(np.array(r.position) - p)) for r, p in zip(results, targets, strict=True)]
    assert np.sqrt(np.mean(np.square(errs))) < bound


def test_lossless_video_reproduces_frames_exactly(tmp_path: Path, renderer: Renderer) -> None:
    frame = renderer.render((1.0, 1.0), seed=1)
    write_video(tmp_path / "one.avi", [frame], codec="FFV1")
    with VideoFileSource(tmp_path / "one.avi") as source:
        ((_, back),) = list(source)
    assert np.array_equal(back, frame)


def test_missing_sources_raise(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="no such video file"):
        VideoFileSource(tmp_path / "absent.avi")
    (tmp_path / "junk.avi").write_bytes(b"not a video")
    with pytest.raises(ParameterError, match="cannot open"):
        VideoFileSource(tmp_path / "junk.avi")
    with pytest.raises(ParameterError, match="index"):
        CameraSource(-1)
    with pytest.raises(ParameterError, match="codec"):
        write_video(tmp_path / "x.avi", [np.zeros((8, 8, 3), np.uint8)], codec="TOOLONG")
