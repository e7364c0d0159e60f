"""Stereo benchmark: 3D accuracy of the calibrated two-camera rig and its per-frame time.

Rig: :func:`castopt.vision.stereo.default_cameras` (two 640x480 cameras, f = 480 px, radial
distortion k1 = -0.08, k2 = 0.01, 2.5 m from the centre of the DAVIDE workspace at bearing 0,
30 degrees above it, 25 degrees either side: 1.83 m baseline), calibrated from rendered images
only (:meth:`StereoRig.calibrate`: cv2.calibrateCamera on 12 chessboard views per camera, then
SQPnP + LM on three boards at known world poses).

Targets: a 4 cm blue ball at uniformly random points of the box 1.5 +- 0.6 m, +-0.7 m, +-0.5 m
(x, y, z) kept when 2-3 m from both cameras and 25 px inside both images (200, or 60 with
``--quick``).  Each frame pair is rendered with sensor noise, the ball is detected in each frame
(contour detector), triangulated (cv2.triangulatePoints) and compared with the rendered centre.

Baseline: what one would write first: the centroid of the binary mask (cv2.moments of the
contour), no undistortion, no sphere correction, triangulated with the same calibrated
projection matrices.

Camera noise: the render-free shortcut (:meth:`StereoRig.observe` with ``render=False``) with
centroid noise for 2, 4 and 6 mm per axis (:meth:`StereoRig.pixel_sigma_for` at each point,
10 draws per point), the Monte Carlo's camera-noise range: the measured error against the
requested one.

Timing: rendering a frame pair, and the estimate from it (detection in both frames,
undistortion, triangulation, checks) after 20 warm-up calls; the render-free shortcut.

Run: ``.venv/bin/python bench/run.py stereo`` (``--quick``: 60 points).
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np
from _common import distribution, load_note, write_results

from castopt.vision import BLUE_TARGET
from castopt.vision.detect import segment
from castopt.vision.stereo import StereoConfig, StereoRig, default_cameras

ACCEPT_RMS_MM = 2.0
CENTRE = np.array([1.5, 0.0, 0.0])
HALF = np.array([0.6, 0.7, 0.5])
#: Noise draws per point of the camera-noise rows (one draw per point leaves the per-axis RMS
#: of 60 points uncertain by ~10 %: the error is mostly along one direction per point).
DRAWS = 10


def targets(rig: StereoRig, n: int, seed: int) -> np.ndarray:
    """``n`` points of the box 2-3 m from both cameras and 25 px inside both images."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        p = CENTRE + rng.uniform(-HALF, HALF)
        d = [np.linalg.norm(p - c.position) for c in rig.truth]
        if min(d) >= 2.0 and max(d) <= 3.0 and rig.in_view(p, 25.0)[0]:
            out.append(p)
    return np.array(out)


def binary_centroid(frame: np.ndarray) -> np.ndarray | None:
    """The baseline's detection: centroid of the single blue contour's binary mask."""
    mask = segment(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV), BLUE_TARGET)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    found = [cv2.moments(c) for c in contours]
    found = [m for m in found if m["m00"] > 3.0]
    if len(found) != 1:
        return None
    m = found[0]
    return np.array([[m["m10"] / m["m00"], m["m01"] / m["m00"]]])


def rendered_errors(rig: StereoRig, pts: np.ndarray, noise_sigma: float = 2.0,
                    blur_sigma: float = 0.0, baseline: bool = False,
                    timings: dict | None = None) -> dict:
    """Errors (m) of rendered frame pairs; statuses counted; optional timings (s)."""
    errors, statuses = [], {}
    for k, p in enumerate(pts):
        t0 = time.perf_counter()
        frames = rig.render(p, seed=k, noise_sigma=noise_sigma, blur_sigma=blur_sigma)
        t1 = time.perf_counter()
        if baseline:
            a, b = (binary_centroid(f) for f in frames)
            if a is None or b is None:
                status, est = "target_lost", None
            else:
                status, est = "ok", rig.triangulate(a, b)[0]
        else:
            m = rig.measure(frames, stamp=k * 0.0625)
            status, est = m.status.value, (m.as_array() if m.ok else None)
        t2 = time.perf_counter()
        if timings is not None:
            timings.setdefault("render", []).append(t1 - t0)
            timings.setdefault("estimate", []).append(t2 - t1)
        statuses[status] = statuses.get(status, 0) + 1
        if est is not None:
            errors.append(est - p)
    return {"errors": np.array(errors).reshape(-1, 3), "statuses": statuses}


def shortcut_errors(rig: StereoRig, pts: np.ndarray, noise_m: float, draws: int = 1,
                    timings: dict | None = None) -> dict:
    """Errors (m) of the render-free shortcut with centroid noise for ``noise_m`` per axis,
    ``draws`` noise draws per point."""
    errors, statuses = [], {}
    for k, p in enumerate(pts):
        sigma = rig.pixel_sigma_for(p, noise_m) if noise_m > 0 else 0.0
        r = rig if sigma == 0.0 else rig.with_config(
            StereoConfig(max_reprojection_px=max(1.0, 5.0 * sigma)))
        for j in range(draws):
            t0 = time.perf_counter()
            m = r.observe(p, stamp=0.0, seed=k * draws + j, pixel_sigma=sigma, render=False)
            if timings is not None:
                timings.setdefault("shortcut", []).append(time.perf_counter() - t0)
            statuses[m.status.value] = statuses.get(m.status.value, 0) + 1
            if m.ok:
                errors.append(m.as_array() - p)
    return {"errors": np.array(errors).reshape(-1, 3), "statuses": statuses}


def summary(e: np.ndarray) -> dict:
    """RMS, median, p90, max of the error norms (mm), per-axis RMS and the mean (bias)."""
    if len(e) == 0:
        return {k: float("nan") for k in ("rms", "median", "p90", "max", "per_axis", "bias")}
    norm = np.linalg.norm(e, axis=1) * 1e3
    d = distribution(norm.tolist())
    return {"rms": float(np.sqrt(np.mean(norm ** 2))), "median": d["median"], "p90": d["p90"],
            "max": d["max"], "per_axis": float(np.sqrt(np.mean(e ** 2)) * 1e3),
            "bias": float(np.linalg.norm(e.mean(axis=0)) * 1e3)}


def calibration_rows(rig: StereoRig) -> tuple[list[str], dict]:
    """Per camera: the estimate against the truth (the estimator never read the truth)."""
    lines = ["| camera | calibrateCamera RMS px | fx error px | k1 error | PnP RMS px | corners "
             "| half turns resolved | position error mm | rotation error mrad |",
             "|---|---|---|---|---|---|---|---|---|"]
    figures = {}
    for cal, truth in zip(rig.calibration, rig.truth, strict=True):
        est = cal.camera
        pos = float(np.linalg.norm(est.position - truth.position) * 1e3)
        rot = float(np.linalg.norm(cv2.Rodrigues(est.R @ truth.R.T)[0]) * 1e3)
        dfx = est.model.fx - truth.model.fx
        dk1 = est.model.k1 - truth.model.k1
        lines.append(f"| {truth.name} | {cal.intrinsics.rms_px:.4f} | {dfx:+.3f} | {dk1:+.2e} "
                     f"| {cal.pnp_rms_px:.4f} | {cal.n_corners} | {cal.half_turns} | {pos:.3f} "
                     f"| {rot:.4f} |")
        figures[f"calibration {truth.name}"] = {
            "calibrate_camera_rms_px": cal.intrinsics.rms_px, "fx_error_px": dfx,
            "k1_error": dk1, "pnp_rms_px": cal.pnp_rms_px, "n_corners": cal.n_corners,
            "position_error_mm": pos, "rotation_error_mrad": rot}
    return lines, figures


def main(quick: bool) -> None:
    """Run the benchmark and write bench/results/stereo.md and .json."""
    n = 60 if quick else 200
    t0 = time.perf_counter()
    rig = StereoRig.calibrate(default_cameras(), seed=0)
    calibration_s = time.perf_counter() - t0
    ideal = StereoRig(truth=rig.truth, calibrated=rig.truth)
    pts = targets(rig, n, seed=2026)
    dist = np.array([[np.linalg.norm(p - c.position) for c in rig.truth] for p in pts])
    timings: dict = {}
    load_before = os.getloadavg()[0]
    scenarios = [
        ("calibrated rig, sensor noise 2 (acceptance)", lambda: rendered_errors(
            rig, pts, timings=timings)),
        ("calibrated rig, sensor noise 6", lambda: rendered_errors(rig, pts, noise_sigma=6.0)),
        ("calibrated rig, blur 1 px, noise 2", lambda: rendered_errors(rig, pts,
                                                                        blur_sigma=1.0)),
        ("calibrated rig, no sphere correction", lambda: rendered_errors(
            rig.with_config(StereoConfig(correct_sphere=False)), pts)),
        ("true cameras (no calibration error), noise 2", lambda: rendered_errors(ideal, pts)),
        ("baseline: binary centroid, no undistortion, no sphere correction",
         lambda: rendered_errors(rig, pts, baseline=True)),
        ("render-free shortcut, no centroid noise (calibration error only)",
         lambda: shortcut_errors(rig, pts, 0.0, timings=timings)),
    ]
    for mm in (2, 4, 6):
        scenarios.append((f"render-free shortcut, camera noise {mm} mm per axis",
                          lambda mm=mm: shortcut_errors(rig, pts, mm * 1e-3, draws=DRAWS)))
    rows, figures = [], {}
    ours = None
    for name, run in scenarios:
        out = run()
        s = summary(out["errors"])
        if ours is None:
            ours = s["rms"]
        ok = out["statuses"].get("ok", 0)
        total = sum(out["statuses"].values())
        rows.append([name, total, ok, s["rms"], s["median"], s["p90"], s["max"], s["per_axis"],
                     s["bias"], s["rms"] / ours])
        figures[name] = {"rms_mm": s["rms"], "median_mm": s["median"], "p90_mm": s["p90"],
                         "max_mm": s["max"], "per_axis_rms_mm": s["per_axis"],
                         "bias_mm": s["bias"], "n": total, "n_ok": ok, "statuses": out["statuses"],
                         "unit": "mm"}
    load_after = os.getloadavg()[0]
    accept = figures[scenarios[0][0]]
    figures["acceptance"] = {"rms_mm": accept["rms_mm"], "limit_mm": ACCEPT_RMS_MM,
                             "pass": bool(accept["rms_mm"] <= ACCEPT_RMS_MM
                                          and accept["n_ok"] == n)}

    # per-frame time: estimate from pre-rendered pairs after a warm-up
    pairs = [rig.render(p, seed=k) for k, p in enumerate(pts[:20])]
    for k in range(20):
        rig.measure(pairs[k % len(pairs)], stamp=0.0)
    est_times = []
    for k in range(10 * len(pairs) if quick else 30 * len(pairs)):
        t = time.perf_counter()
        rig.measure(pairs[k % len(pairs)], stamp=0.0)
        est_times.append(time.perf_counter() - t)
    timing = {"render a frame pair": timings["render"],
              "estimate from a frame pair (detect x2, undistort, triangulate, checks)":
                  est_times,
              "render-free shortcut (observe, render=False)": timings["shortcut"]}
    t_lines = ["| per frame pair | calls | median ms | p90 ms | p99 ms | max ms |",
               "|---|---|---|---|---|---|"]
    for name, samples in timing.items():
        d = distribution([1e3 * s for s in samples])
        t_lines.append(f"| {name} | {d['n']} | {d['median']:.3f} | {d['p90']:.3f} | "
                       f"{d['p99']:.3f} | {d['max']:.3f} |")
        figures[f"time: {name}"] = {"median_ms": d["median"], "p90_ms": d["p90"],
                                    "p99_ms": d["p99"], "n": d["n"], "unit": "ms"}
    figures["calibration_s"] = {"value": calibration_s, "unit": "s"}
    figures["load_average_1min"] = {"before": load_before, "after": load_after}
    cal_lines, cal_figures = calibration_rows(rig)
    figures.update(cal_figures)
    figures["target_distance_m"] = {"min": float(dist.min()), "max": float(dist.max()),
                                    "unit": "m"}
    noise_lines = []
    for mm in (2, 4, 6):
        got = figures[f"render-free shortcut, camera noise {mm} mm per axis"]["per_axis_rms_mm"]
        noise_lines.append(f"{mm} mm: measured {got:.2f} mm")
    notes = "\n".join([
        f"Errors are 3D distances (mm) between the estimate and the rendered ball centre over "
        f"{n} points {dist.min():.2f}-{dist.max():.2f} m from the cameras; `ok` counts frame "
        "pairs with a position; per-axis RMS is sqrt(mean of the squared coordinates of the "
        "error) and bias the norm of the mean error. Last column: RMS over the first row's. "
        f"Acceptance (issue 16): RMS <= {ACCEPT_RMS_MM:g} mm on rendered frames at 2-3 m: "
        f"{accept['rms_mm']:.3f} mm, {'pass' if figures['acceptance']['pass'] else 'FAIL'}.",
        "",
        "Camera noise rows: requested per-axis error against the measured one ("
        + "; ".join(noise_lines) + "); the error is mostly along the viewing direction. The "
        "ray check is widened to 5 sigma of the centroid noise there.",
        "", "## Calibration (estimated from rendered images, compared with the true cameras)",
        "", *cal_lines, "",
        f"Calibration of both cameras took {calibration_s:.1f} s (12 chessboard views and 3 "
        "world boards per camera, rendering included).",
        "", "## Per-frame time", "", *t_lines, "",
        f"Rendering is dominated by drawing the 640x480x3 sensor noise. {load_note()}; 1-minute "
        f"load {load_before:.2f} before and {load_after:.2f} after the accuracy runs.",
    ])
    write_results("stereo", "Stereo vision: 3D accuracy of the calibrated rig",
                  ["scenario", "frame pairs", "ok", "RMS mm", "median mm", "p90 mm", "max mm",
                   "per-axis RMS mm", "bias mm", "RMS / first"], rows, figures, notes=notes)


if __name__ == "__main__":
    from _common import run_main

    run_main(main, __doc__)
