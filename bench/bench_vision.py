"""Vision benchmark: world-position accuracy over random targets and per-frame latency.

Accuracy: for each scenario, >= 500 uniformly random target positions in the workspace
(x in [-0.5, 2.5] m, y in [0, 2.2] m), camera 3 m in front of the plane, 640x480, sensor noise
sigma = 2 grey levels; the tracker is calibrated once from a target-free frame and then maps each
frame's target to the plane. Error = distance between the tracker's position and the rendered one.

Baseline: what one would write first with OpenCV: segment the whole frame in HSV, take the
centroid of the binary contour (``cv2.moments(contour)``) for markers and target, fit
``cv2.findHomography`` (same marker matching), no distortion correction.

Latency: ``Tracker.process`` on pre-rendered frames (detection, calibration reuse, mapping),
after 50 warm-up calls; also with re-calibration on every frame, and the baseline pipeline.

Run: ``.venv/bin/python bench/run.py vision`` (``--quick``: 100 positions, fewer timing calls).
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np
from _common import distribution, write_results

from castopt.vision import (
    BLUE_TARGET,
    DEFAULT_MARKERS,
    RED_MARKER,
    Box,
    CameraModel,
    Renderer,
    SceneOptions,
    Tracker,
    TrackerConfig,
    calibrate,
    random_targets,
)
from castopt.vision.detect import segment

TARGET_RADIUS = 0.04


class BinaryCentroidBaseline:
    """Full-frame HSV segmentation, binary contour centroids, homography, no undistortion."""

    def __init__(self) -> None:
        self.H: np.ndarray | None = None

    @staticmethod
    def _centroids(frame: np.ndarray, colour: object) -> list[tuple[float, float]]:
        mask = segment(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV), colour)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        out = []
        for c in contours:
            m = cv2.moments(c)
            if m["m00"] > 3.0:
                out.append((m["m10"] / m["m00"], m["m01"] / m["m00"]))
        return out

    def calibrate(self, frame: np.ndarray) -> None:
        pts = np.array(self._centroids(frame, RED_MARKER))
        self.H = calibrate(DEFAULT_MARKERS, pts).H

    def process(self, frame: np.ndarray) -> tuple[float, float] | None:
        found = self._centroids(frame, BLUE_TARGET)
        if len(found) != 1:
            return None
        w = cv2.perspectiveTransform(np.array(found, float).reshape(1, 1, 2), self.H)
        return float(w[0, 0, 0]), float(w[0, 0, 1])


def accuracy(camera: CameraModel, opts: SceneOptions, targets: np.ndarray, *,
             correct_distortion: bool = True, baseline: bool = False) -> dict:
    """Errors (m) of one scenario; statuses counted."""
    renderer = Renderer(camera)
    calib_frame = renderer.render(None, opts, seed=10_000)
    if baseline:
        tracker = BinaryCentroidBaseline()
        tracker.calibrate(calib_frame)
    else:
        tracker = Tracker(camera=camera if correct_distortion else None)
        outcome = tracker.calibrate(calib_frame)
        if not outcome.ok:
            raise RuntimeError(f"calibration failed: {outcome.message}")
    errors, statuses = [], {}
    for k, (x, y) in enumerate(targets):
        frame = renderer.render((x, y), opts, seed=k)
        if baseline:
            pos = tracker.process(frame)
            status = "ok" if pos is not None else "none"
        else:
            res = tracker.process(frame, k / 16.0)
            pos, status = res.position, res.status.value
        statuses[status] = statuses.get(status, 0) + 1
        if pos is not None:
            errors.append(float(np.hypot(pos[0] - x, pos[1] - y)))
    return {"errors": np.array(errors), "statuses": statuses}


def occlusion_sweep(n: int) -> list[list]:
    """Status counts and largest accepted error when a box hides part of the target."""
    camera = CameraModel()
    renderer = Renderer(camera)
    tracker = Tracker(camera=camera)
    tracker.calibrate(renderer.render(None, seed=1))
    rows = []
    for cut in (0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0):
        counts: dict[str, int] = {}
        worst = 0.0
        for k, (x, y) in enumerate(random_targets(n, seed=77, margin=0.05)):
            edge = TARGET_RADIUS - 2 * TARGET_RADIUS * cut  # chord's distance from the centre
            side = k % 4  # the hidden side: right, left, top, bottom
            if side == 0:
                box = Box(x + edge, y - 0.2, x + 0.3, y + 0.2)
            elif side == 1:
                box = Box(x - 0.3, y - 0.2, x - edge, y + 0.2)
            elif side == 2:
                box = Box(x - 0.2, y + edge, x + 0.2, y + 0.3)
            else:
                box = Box(x - 0.2, y - 0.3, x + 0.2, y - edge)
            opts = SceneOptions(occluders=(box,) if cut > 0 else ())
            res = tracker.process(renderer.render((x, y), opts, seed=k), 0.0)
            counts[res.status.value] = counts.get(res.status.value, 0) + 1
            if res.ok:
                worst = max(worst, float(np.hypot(res.position[0] - x, res.position[1] - y)))
        rows.append([cut, n, counts.get("ok", 0), counts.get("occluded", 0),
                     counts.get("target_lost", 0), worst * 1e3])
    return rows


def latency(process, frames: list[np.ndarray], calls: int) -> dict:
    """Per-call wall time distribution (ms) of ``process(frame, t)`` after 50 warm-up calls."""
    for k in range(50):
        process(frames[k % len(frames)], k / 16.0)
    samples = []
    for k in range(calls):
        frame = frames[k % len(frames)]
        t0 = time.perf_counter()
        process(frame, k / 16.0)
        samples.append((time.perf_counter() - t0) * 1e3)
    return distribution(samples)


def main(quick: bool) -> None:
    """Run the benchmark and write bench/results/vision.md and .json."""
    n = 100 if quick else 600
    calls = 300 if quick else 3000
    targets = random_targets(n, seed=2026)
    nominal = CameraModel()
    distorted = CameraModel(k1=-0.15, k2=0.02)
    tilted = CameraModel(yaw=0.04, pitch=-0.03, roll=0.02)
    noise = SceneOptions(noise_sigma=2.0)
    scenarios = [
        ("nominal (fronto-parallel, sigma=2)", nominal, noise, {}),
        ("radial distortion k1=-0.15, k2=0.02, corrected", distorted, noise, {}),
        ("camera yaw 2.3, pitch -1.7, roll 1.1 deg", tilted, noise, {}),
        ("blur 1 px, gain 0.7, gradient 0.3", nominal,
         SceneOptions(noise_sigma=2.0, blur_sigma=1.0, gain=0.7, gradient=0.3), {}),
        ("noise sigma=6", nominal, SceneOptions(noise_sigma=6.0), {}),
        ("baseline: binary centroids, nominal", nominal, noise, {"baseline": True}),
        ("radial distortion, NOT corrected", distorted, noise, {"correct_distortion": False}),
        ("baseline: binary centroids, distortion", distorted, noise, {"baseline": True}),
    ]
    rows, figures = [], {}
    ours_rms = None
    for name, camera, opts, kw in scenarios:
        out = accuracy(camera, opts, targets, **kw)
        e = out["errors"] * 1e3
        d = distribution(e) if len(e) else {k: float("nan") for k in
                                             ("median", "p90", "p99", "max")}
        rms = float(np.sqrt(np.mean(e ** 2))) if len(e) else float("nan")
        if ours_rms is None:
            ours_rms = rms
        rows.append([name, n, len(e), rms, d["median"], d["p90"], d["p99"], d["max"],
                     rms / ours_rms])
        figures[name] = {"rms_mm": rms, "median_mm": d["median"], "p99_mm": d["p99"],
                         "max_mm": d["max"], "n": n, "n_ok": len(e), "statuses": out["statuses"],
                         "unit": "mm"}

    renderer = Renderer(nominal)
    frames = [renderer.render(p, noise, seed=k) for k, p in enumerate(random_targets(64, seed=5))]
    tracker = Tracker(camera=nominal)
    tracker.calibrate(renderer.render(None, noise, seed=1))
    every = Tracker(camera=nominal, config=TrackerConfig(recalibrate="every_frame"))
    base = BinaryCentroidBaseline()
    base.calibrate(renderer.render(None, noise, seed=1))

    def base_every(frame: np.ndarray, t: float) -> None:
        base.calibrate(frame)
        base.process(frame)

    load_before = os.getloadavg()[0]
    timings = {
        "Tracker.process (calibration reused)": latency(tracker.process, frames, calls),
        "Tracker.process (re-calibrate every frame)": latency(every.process, frames, calls),
        "baseline (full-frame, calibration reused)": latency(lambda f, t: base.process(f),
                                                             frames, calls),
        "baseline (full-frame, re-calibrate every frame)": latency(base_every, frames, calls),
    }
    load_after = os.getloadavg()[0]
    figures["load_average_1min"] = {"before_timing": load_before, "after_timing": load_after}
    ref = timings["Tracker.process (calibration reused)"]["median"]
    lat_lines = ["| processing per 640x480 frame | calls | median ms | p90 ms | p99 ms | "
                 "max ms | median / ours |", "|---|---|---|---|---|---|---|"]
    for name, d in timings.items():
        lat_lines.append(f"| {name} | {d['n']} | {d['median']:.3f} | {d['p90']:.3f} | "
                         f"{d['p99']:.3f} | {d['max']:.3f} | {d['median'] / ref:.2f} |")
        figures[f"latency: {name}"] = {"median_ms": d["median"], "p99_ms": d["p99"],
                                       "p90_ms": d["p90"], "n": d["n"], "unit": "ms"}

    occ = occlusion_sweep(60 if quick else 200)
    occ_lines = ["| hidden fraction of the diameter | frames | ok | occluded | target_lost | "
                 "largest error of an ok frame, mm |", "|---|---|---|---|---|---|"]
    for cut, m, ok, oc, lost, worst in occ:
        occ_lines.append(f"| {cut:.2f} | {m} | {ok} | {oc} | {lost} | {worst:.3f} |")
        figures[f"occlusion {cut:.2f}"] = {"ok": ok, "occluded": oc, "target_lost": lost,
                                           "worst_ok_error_mm": worst}

    notes = "\n".join([
        "Errors are world-plane distances in mm between the tracker's position and the rendered "
        "target centre; `ok` counts frames with a position. Camera 3 m in front of the plane, "
        "640x480, f = 480 px (6.25 mm per pixel at the plane), target disc radius 4 cm, "
        "8 red markers (radius 3 cm) around the workspace. The tracker is calibrated once from a "
        "target-free frame of the same scenario. Last column: RMS over the nominal RMS.",
        "", "## Per-frame latency (after 50 warm-up calls)", "", *lat_lines, "",
        f"1-minute load average {load_before:.2f} before and {load_after:.2f} after the timing "
        f"on {os.cpu_count()} cores: above the core count the tail (p90, p99) is the scheduler "
        "preempting the process, not the tracker's work.", "",
        "## Partial occlusion: statuses and the error of accepted frames", "",
        "A box hides a chord of the target (the given fraction of its diameter; the hidden side "
        "cycles through right, left, top, bottom).", "", *occ_lines,
    ])
    write_results("vision", "Vision: world-position accuracy over random targets",
                  ["scenario", "targets", "ok", "RMS mm", "median mm", "p90 mm", "p99 mm",
                   "max mm", "RMS / nominal"], rows, figures, notes=notes)


if __name__ == "__main__":
    import sys

    main(quick="--quick" in sys.argv)
