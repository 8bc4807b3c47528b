"""Simulator: stereo render time per pair and physics step time, by scene.

Run from the repository root::

    python bench/sim.py            # 30 pairs per scene
    python bench/sim.py --quick    # 8 pairs per scene

Each scene is a world stepped to a representative moment (gear landed, jaws closing, net in
view, AUV mid-approach), then ``render_stereo()`` is timed over N pairs: CPU time of this process
(``time.process_time``, one OpenCV thread, so other jobs on the machine do not inflate it) median
and p95, and the wall-clock median. The figures are printed with two ratios measured in the same
run: CPU render / 33.3 ms (the 30 Hz frame period the twin must keep up with) and CPU render /
CPU of bare ``cv2.StereoSGBM.compute`` on the same rectified pair (what perception spends on
each frame).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

FRAME_PERIOD_MS = 1000.0 / 30.0
DT = 0.005


def _scene(name: str):
    from cormorant.msgs.types import ClampCmd
    from cormorant.sim import make_world

    if name == "uaav landed":
        w = make_world("uaav-nominal", 1, hold_s=100.0)
        t_end = 4.0
    elif name == "uaav jaws closing":
        w = make_world("uaav-nominal", 1, hold_s=100.0)
        t_end = 3.0
    elif name == "uaav turbid":
        w = make_world("uaav-turbid", 1, hold_s=100.0)
        t_end = 4.0
    elif name == "uaav bubbles":
        w = make_world("uaav-bubbles", 1, hold_s=100.0)
        t_end = 4.0
    elif name == "uaav net":
        w = make_world("uaav-net", 1)
        t_end = 4.0
    else:
        w = make_world("auv-iterative", 1)
        t_end = 1.0
    while w.t < t_end:
        w.step(DT)
    if name == "uaav jaws closing":
        w.clamp_command(ClampCmd(stamp=w.t, action="close", target_gap_m=0.135))
    return w


def measure(name: str, pairs: int) -> dict[str, float]:
    import cv2

    w = _scene(name)
    w.render_stereo()  # warm: textures, caches
    times, wall = [], []
    for _ in range(pairs):
        for _ in range(7):  # ~one 30 Hz frame of physics between pairs
            w.step(DT)
        t0, c0 = time.perf_counter(), time.process_time()
        left, right = w.render_stereo()
        times.append((time.process_time() - c0) * 1000.0)
        wall.append((time.perf_counter() - t0) * 1000.0)
    c0 = time.process_time()
    for _ in range(200):
        w.step(DT)
    step_us = (time.process_time() - c0) / 200 * 1e6
    rect = w.calibration.rectification
    lr, rr = rect.rectify(left, right)
    gl, gr = cv2.cvtColor(lr, cv2.COLOR_BGR2GRAY), cv2.cvtColor(rr, cv2.COLOR_BGR2GRAY)
    sg = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=128, blockSize=5, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY
    )
    sgbm = []
    for _ in range(3):
        c0 = time.process_time()
        sg.compute(gl, gr)
        sgbm.append((time.process_time() - c0) * 1000.0)
    med = float(np.median(times))
    return {
        "wall_ms": float(np.median(wall)),
        "median_ms": med,
        "p95_ms": float(np.percentile(times, 95)),
        "step_us": step_us,
        "sgbm_ms": float(np.median(sgbm)),
        "vs_frame": med / FRAME_PERIOD_MS,
        "vs_sgbm": med / float(np.median(sgbm)),
    }


SCENES = ["uaav landed", "uaav jaws closing", "uaav turbid", "uaav bubbles", "uaav net", "auv"]


def main() -> None:
    import cv2

    cv2.setNumThreads(1)  # one core, as the brief of the renderer says
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=30)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    pairs = 8 if args.quick else args.pairs
    print(
        "| scene | render CPU median / p95 (ms per pair) | wall median (ms) | CPU / 33.3 ms "
        "| CPU / SGBM | step CPU (us) |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for name in SCENES:
        r = measure(name, pairs)
        print(
            f"| {name} | {r['median_ms']:.1f} / {r['p95_ms']:.1f} | {r['wall_ms']:.1f} "
            f"| {r['vs_frame']:.2f} | {r['vs_sgbm']:.2f} | {r['step_us']:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
