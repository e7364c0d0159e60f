"""Vision benchmark: accuracy over random targets, estimated intrinsics, stale calibration, latency.

Accuracy: for each scenario, uniformly random target positions in the workspace
(x in [-0.5, 2.5] m, y in [0, 2.2] m; 600, or 100 with ``--quick``), camera 3 m in front of the
plane, 640x480, sensor noise sigma = 2 grey levels; the tracker is calibrated once from a
target-free frame and then maps each frame's target to the plane. Error = distance between the
tracker's position and the rendered one.

Intrinsics: ``cv2.calibrateCamera`` on 12 rendered chessboard views
(:func:`castopt.vision.intrinsics.synthetic_intrinsics`); the estimate against the renderer's
camera, and the tracker's accuracy with the estimated intrinsics against the true ones.

Stale calibration: the marker reprojection error of unmoved frames (what ``stale_px`` must stay
above) and the statuses of shifted, mirrored and rotated frames.

Baseline: what one would write first with OpenCV: segment the whole frame in HSV, take the
centroid of the binary contour (``cv2.moments(contour)``) for markers and target, fit
``cv2.findHomography`` to every matched marker (same matching; no outlier rejection, no limit on
the reprojection error), no distortion correction.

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
from castopt.vision.intrinsics import synthetic_intrinsics, undistortion_mismatch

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
        self.H = calibrate(DEFAULT_MARKERS, pts, ransac_px=50.0, max_rms_px=50.0).H

    def process(self, frame: np.ndarray) -> tuple[float, float] | None:
        found = self._centroids(frame, BLUE_TARGET)
        if len(found) != 1:
            return None
        w = cv2.perspectiveTransform(np.array(found, float).reshape(1, 1, 2), self.H)
        return float(w[0, 0, 0]), float(w[0, 0, 1])


def accuracy(camera: CameraModel, opts: SceneOptions, targets: np.ndarray, *,
             model: CameraModel | None | str = "truth", baseline: bool = False,
             config: TrackerConfig | None = None) -> dict:
    """Errors (m) of one scenario; statuses counted.

    ``model``: the camera model the tracker undistorts with: ``"truth"`` (the renderer's), an
    estimated one, or ``None`` (no correction).  A calibration that fails is reported (every
    frame then fails too), not raised.
    """
    renderer = Renderer(camera)
    calib_frame = renderer.render(None, opts, seed=10_000)
    calibration = {}
    if baseline:
        tracker = BinaryCentroidBaseline()
        tracker.calibrate(calib_frame)
    else:
        tracker = Tracker(camera=camera if model == "truth" else model, config=config)
        outcome = tracker.calibrate(calib_frame)
        calibration = {"ok": outcome.ok, "message": outcome.message,
                       "rms_px": outcome.calibration.rms_px if outcome.ok else None}
    errors, statuses, reprojection = [], {}, []
    for k, (x, y) in enumerate(targets):
        frame = renderer.render((x, y), opts, seed=k)
        if baseline:
            pos = tracker.process(frame)
            status = "ok" if pos is not None else "none"
        else:
            res = tracker.process(frame, k / 16.0)
            pos, status = res.position, res.status.value
            if res.reprojection_px is not None:
                reprojection.append(res.reprojection_px)
        statuses[status] = statuses.get(status, 0) + 1
        if pos is not None:
            errors.append(float(np.hypot(pos[0] - x, pos[1] - y)))
    return {"errors": np.array(errors), "statuses": statuses, "calibration": calibration,
            "max_reprojection_px": max(reprojection) if reprojection else None}


def _translate(frame: np.ndarray, du: float) -> np.ndarray:
    M = np.float32([[1, 0, du], [0, 1, 0]])
    return cv2.warpAffine(frame, M, (frame.shape[1], frame.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


def stale_checks(n: int) -> list[list]:
    """Statuses of frames whose camera moved or that are flipped, against a calibration from an
    unmoved frame: counts, the reprojection error reported, and the error of any ok frame."""
    camera = CameraModel()
    renderer = Renderer(camera)
    moved = {du: Renderer(CameraModel(position=(1.0 + du * 3.0 / 480, 1.1, 3.0)))
             for du in (1.0, 15.0)}
    cases = {
        "unmoved": lambda p, k: renderer.render(p, seed=k),
        "image shifted 0.1 px (0.6 mm)": lambda p, k: _translate(renderer.render(p, seed=k), 0.1),
        "image shifted 0.5 px (3 mm)": lambda p, k: _translate(renderer.render(p, seed=k), 0.5),
        "camera moved 6 mm (1 px)": lambda p, k: moved[1.0].render(p, seed=k),
        "camera moved 94 mm (15 px)": lambda p, k: moved[15.0].render(p, seed=k),
        "mirrored (left-right)": lambda p, k: renderer.render(p, seed=k)[:, ::-1],
        "upside down": lambda p, k: renderer.render(p, seed=k)[::-1],
        "rotated 180 deg": lambda p, k: renderer.render(p, seed=k)[::-1, ::-1],
    }
    rows = []
    for name, make in cases.items():
        tracker = Tracker(camera=camera)
        tracker.calibrate(renderer.render(None, seed=1))
        counts: dict[str, int] = {}
        reprojection, worst = [], 0.0
        for k, (x, y) in enumerate(random_targets(n, seed=31)):
            res = tracker.process(np.ascontiguousarray(make((x, y), k)), k / 16.0)
            counts[res.status.value] = counts.get(res.status.value, 0) + 1
            if res.reprojection_px is not None and np.isfinite(res.reprojection_px):
                reprojection.append(res.reprojection_px)
            if res.ok:
                worst = max(worst, float(np.hypot(res.position[0] - x, res.position[1] - y)))
        rows.append([name, n, counts.get("ok", 0), counts.get("calibration_stale", 0),
                     float(np.median(reprojection)) if reprojection else float("nan"),
                     worst * 1e3])
    return rows


def intrinsics_rows() -> tuple[list[list], dict, dict[str, CameraModel]]:
    """Estimated against true intrinsics for the nominal and the distorted camera."""
    rows, figures, estimated = [], {}, {}
    for label, truth in (("nominal", CameraModel()),
                         ("distorted k1=-0.15, k2=0.02", CameraModel(k1=-0.15, k2=0.02))):
        t0 = time.perf_counter()
        est = synthetic_intrinsics(truth, n_views=12, seed=0)
        seconds = time.perf_counter() - t0
        got, want = est.camera.intrinsics(), truth.intrinsics()
        mismatch = undistortion_mismatch(est.camera, truth)
        estimated[label] = est.camera
        for name in ("fx", "fy", "cx", "cy", "k1", "k2"):
            rows.append([label, name, want[name], got[name], got[name] - want[name],
                         est.std[name]])
        figures[f"intrinsics {label}"] = {
            "estimated": got, "truth": want, "std": est.std, "rms_px": est.rms_px,
            "n_views": est.n_views, "n_outliers": est.n_outliers,
            "undistortion_mismatch_px": mismatch, "seconds": seconds}
    return rows, figures, estimated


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
    intr_rows, intr_figures, estimated = intrinsics_rows()
    est_nominal = estimated["nominal"]
    est_distorted = estimated["distorted k1=-0.15, k2=0.02"]
    relaxed = TrackerConfig(ransac_px=50.0, max_rms_px=50.0, stale_px=60.0)
    scenarios = [
        ("nominal (fronto-parallel, sigma=2)", nominal, noise, {}),
        ("nominal, estimated intrinsics", nominal, noise, {"model": est_nominal}),
        ("radial distortion k1=-0.15, k2=0.02, corrected with the true intrinsics", distorted,
         noise, {}),
        ("radial distortion, corrected with the estimated intrinsics", distorted, noise,
         {"model": est_distorted}),
        ("camera yaw 2.3, pitch -1.7, roll 1.1 deg", tilted, noise, {}),
        ("blur 1 px, gain 0.7, gradient 0.3", nominal,
         SceneOptions(noise_sigma=2.0, blur_sigma=1.0, gain=0.7, gradient=0.3), {}),
        ("noise sigma=6", nominal, SceneOptions(noise_sigma=6.0), {}),
        ("baseline: binary centroids, nominal", nominal, noise, {"baseline": True}),
        ("radial distortion, NOT corrected (refused: calibration_failed)", distorted, noise,
         {"model": None}),
        ("radial distortion, NOT corrected, fit limits relaxed", distorted, noise,
         {"model": None, "config": relaxed}),
        ("baseline: binary centroids, distortion", distorted, noise, {"baseline": True}),
    ]
    rows, figures = [], dict(intr_figures)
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
                         "calibration": out["calibration"],
                         "max_frame_reprojection_px": out["max_reprojection_px"], "unit": "mm"}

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

    intr_lines = ["| camera | parameter | truth | estimated | error | std (OpenCV) |",
                  "|---|---|---|---|---|---|"]
    for label, name, want, got, err, std in intr_rows:
        intr_lines.append(f"| {label} | {name} | {want:.5g} | {got:.5g} | {err:+.3g} | "
                          f"{std:.2g} |")
    cal_lines = ["| camera | calibrateCamera RMS px | views | undistortion mismatch px | "
                 "marker fit RMS px, estimated / true | target RMS mm, estimated / true |",
                 "|---|---|---|---|---|---|"]
    for label, est_name, true_name in (
            ("nominal", "nominal, estimated intrinsics", "nominal (fronto-parallel, sigma=2)"),
            ("distorted k1=-0.15, k2=0.02",
             "radial distortion, corrected with the estimated intrinsics",
             "radial distortion k1=-0.15, k2=0.02, corrected with the true intrinsics")):
        f = intr_figures[f"intrinsics {label}"]
        e, t = figures[est_name], figures[true_name]
        cal_lines.append(
            f"| {label} | {f['rms_px']:.4f} | {f['n_views']} | "
            f"{f['undistortion_mismatch_px']:.3f} | {e['calibration']['rms_px']:.4f} / "
            f"{t['calibration']['rms_px']:.4f} | {e['rms_mm']:.4f} / {t['rms_mm']:.4f} |")
    stale = stale_checks(20 if quick else 60)
    stale_lines = ["| frames (calibrated on an unmoved frame) | frames | ok | calibration_stale | "
                   "median reprojection px | largest error of an ok frame, mm |",
                   "|---|---|---|---|---|---|"]
    for name, m, ok, st, rep_px, worst in stale:
        stale_lines.append(f"| {name} | {m} | {ok} | {st} | {rep_px:.3g} | {worst:.3f} |")
        figures[f"stale: {name}"] = {"frames": m, "ok": ok, "calibration_stale": st,
                                     "median_reprojection_px": rep_px, "worst_ok_error_mm": worst}
    reproj = {name: figures[name]["max_frame_reprojection_px"] for name, _, _, kw in scenarios
              if not kw.get("baseline") and kw.get("model", "truth") is not None}

    notes = "\n".join([
        "Errors are world-plane distances in mm between the tracker's position and the rendered "
        "target centre; `ok` counts frames with a position. Camera 3 m in front of the plane, "
        "640x480, f = 480 px (6.25 mm per pixel at the plane), target disc radius 4 cm, "
        "8 red markers (radius 3 cm) around the workspace. The tracker is calibrated once from a "
        "target-free frame of the same scenario. Last column: RMS over the nominal RMS. "
        "'NOT corrected' with the default limits: the homography alone cannot absorb the "
        "distortion, RANSAC keeps 4 markers and the calibration is refused; with the limits "
        "relaxed (RANSAC 50 px, max RMS 50 px) it shows the error the correction removes.",
        "", "## Intrinsics estimated with cv2.calibrateCamera", "",
        "12 rendered views of a 9 x 6 chessboard (15 cm squares; camera 2.2-3.0 m from the "
        "board, yaw and pitch 0.1-0.45 rad, board centre anchored over the image), corners by "
        "cv2.findChessboardCorners + cv2.cornerSubPix, tangential terms and k3 held at zero.",
        "", *intr_lines, "",
        "Undistortion mismatch: largest difference over the image (16 px grid) between the two "
        "models' undistorted pixels after the best homography between them (the plane "
        "calibration absorbs a homography). Marker fit RMS: the plane calibration's reprojection "
        "error with each model.", "", *cal_lines, "",
        "## Stale calibration: per-frame marker check", "",
        "Largest per-frame marker reprojection error in the corrected scenarios above (px): "
        + ", ".join(f"{k}: {v:.3g}" for k, v in reproj.items())
        + f". Threshold stale_px = {TrackerConfig().stale_px} px.", "", *stale_lines, "",
        "## Per-frame latency (after 50 warm-up calls)", "", *lat_lines, "",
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
    from _common import run_main

    run_main(main, __doc__)
