"""Landing-gear perception: accuracy by condition on simulated frames, and time per frame.

Run from the repository root::

    python bench/perception.py              # the table of docs/benchmarks.md (a few minutes)
    python bench/perception.py --frames 4   # quicker, fewer frames per condition

Frames are rendered by the simulator (``cormorant.sim.make_world``) with seeded random landings:
offsets |x| <= 100 mm (between the open jaws), |y| <= 150 mm, radius <= 150 mm, yaw to 38 deg. Each
world is stepped until the gear has landed (or, for the net and the debris, for a few seconds),
then one stereo pair is rendered and run through ``GearPipeline``. Errors are against
``world.truth()`` in the camera frame: centre (3D distance), direction (angle, sign-free),
spacing. Clutter: 3-12 pebbles and shells around the landing (0-2 of them between a jaw and a
skid), a net drifting 4-8 cm above the deck with a 5-10 cm mesh (each frame another), both in
turbid water, and the net of ``uaav-net`` 14 cm up (above the deck band, near the camera). For
every detected gear, what the simulator put in the jaws' sweep (``sweep_truth``) is set against
the obstructions the pipeline reported. Timing is the median over the same frames of the whole
pipeline and of bare SGBM (``cv2.StereoSGBM.compute`` with the same parameters on the same
rectified pair), interleaved frame by frame, printed as
ratios: pipeline / SGBM and pipeline / the 33 ms frame period. These frames are independent, so
each is measured whole (``GearPipeline.forget_track``): the time to find a gear.

Tracking (``--sequences``, 0 = skip): landings of the same envelope as 30-frame sequences at 30 Hz,
from the last 5 cm of the descent through touchdown, each through a fresh pipeline in order, as
the gear node runs it: the first frame whole, then windows around the gear (``gear.track``).
Errors are over every detected frame, and over those after touchdown; time is the median over
all frames (whole ones included) beside bare full-range SGBM on the same frames.
"""

from __future__ import annotations

import argparse
import time
import zlib
from dataclasses import dataclass, field

import numpy as np

FRAME_PERIOD_MS = 1000.0 / 30.0

# name -> (scenario, overrides, object present)
CONDITIONS: dict[str, tuple[str, dict, bool]] = {
    "clean": ("uaav-nominal", {}, True),
    "turbid": ("uaav-turbid", {}, True),
    "bubbles": ("uaav-bubbles", {}, True),
    "gear among pebbles and shells": ("uaav-gear-debris", {"clutter__in_sweep": (0, 2)}, True),
    "gear under a drifting net": ("uaav-gear-net", {}, True),
    "both, in turbid water": ("uaav-gear-clutter-turbid", {}, True),
    "gear under a net 14 cm up": ("uaav-nominal", {"net__enabled": True}, True),
    "held by the jaws": ("uaav-nominal", {}, True),
    "fishing net only": ("uaav-net", {}, False),
    "debris only": ("uaav-debris", {}, False),
}
NETS = ("gear under a drifting net", "both, in turbid water")  # a net of another density each


def net_of(rng: np.random.Generator) -> dict:
    """A drifting net of varying density: mesh 5-10 cm, 4-8 cm above the deck, placed anew."""
    return {
        "net__mesh_m": float(rng.uniform(0.05, 0.10)),
        "net__height_m": float(rng.uniform(0.04, 0.08)),
        "net__start_m": (float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.05, 0.05))),
    }


def sweep_truth(w) -> list[str]:
    """What the simulator put in the jaws' sweep (strictly inside it: under the jaws' tops,
    clear of the jaws' faces and the skids by the pipeline's own margins): "debris" per deck
    item, "strand" per net thread."""
    from cormorant.config import ClampConfig
    from cormorant.control.clamp import JawSweep, closure_target_m
    from cormorant.perception.gear.clutter import JAW_CLEAR_M, SKID_CLEAR_M
    from cormorant.sim.clutter import items_in_sweep

    t = w.truth()
    if t.gear_center_platform_m is None:
        return []
    cfg = ClampConfig()
    r, length = t.extras["skid_radius_m"], t.extras["skid_length_m"]
    sweep = JawSweep.of(w.clamp_status().gap_m, closure_target_m(t.gear_spacing_m, 2 * r, cfg), cfg)
    kinds = ["debris" for _ in items_in_sweep(t.extras.get("clutter", []), sweep, JAW_CLEAR_M)]
    th = t.gear_yaw_platform_rad
    u = np.array([-np.sin(th), np.cos(th), 0.0])
    v = np.array([np.cos(th), np.sin(th), 0.0])
    c = np.array(t.gear_center_platform_m)
    axes = [(c + sv * t.gear_spacing_m / 2 * v, u) for sv in (-1.0, 1.0)]
    for lines in w.scene().lines:
        for poly in lines.polylines:
            inside = sweep.contains(poly) & (np.abs(poly[:, 0]) <= sweep.outer_m - JAW_CLEAR_M)
            for a, d in axes:
                off = poly - a
                along = np.clip(off @ d, -(length / 2 - r), length / 2 - r)
                inside &= np.linalg.norm(off - np.outer(along, d), axis=1) > r + SKID_CLEAR_M
            if inside.sum() >= 3:
                kinds.append("strand")
    return kinds


@dataclass
class Row:
    frames: int = 0
    detected: int = 0
    center_mm: list[float] = field(default_factory=list)
    dir_deg: list[float] = field(default_factory=list)
    spacing_mm: list[float] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)
    sgbm_ms: list[float] = field(default_factory=list)
    stages: list[dict] = field(default_factory=list)
    rejections: list[str] = field(default_factory=list)
    obstructed: int = 0  # detected frames with something in the jaws' sweep (truth)
    reported: int = 0  # of those, the frames where the pipeline reported it
    false_obstruction: int = 0  # detected frames reporting one where the truth has none


def landing(rng: np.random.Generator) -> dict:
    """A random landing within the paper's envelope (150 mm radius, 38 deg)."""
    while True:
        x, y = rng.uniform(-0.10, 0.10), rng.uniform(-0.15, 0.15)
        if np.hypot(x, y) <= 0.15:
            break
    return {
        "offset_x_m": float(x),
        "offset_y_m": float(y),
        "angle_deg": float(rng.uniform(-38, 38)),
    }


JAW_CLEARANCE_M = 0.015  # the skids land between the open jaws, not inside them


def gear_placement_ok(w) -> bool:
    """The landed gear is physically between the open jaws and wholly in the picture.

    The simulator lets a skid pass through a jaw (a real one would rest on it), and a landing far
    along y puts a skid's end out of the camera's view; neither is what the accuracy table is
    about (both are reported as limits in docs/perception-gear.md).
    """
    t = w.truth()
    if t.gear_center_platform_m is None:
        return False
    x, y, z = t.gear_center_platform_m
    th = t.gear_yaw_platform_rad
    r = float(t.extras.get("skid_radius_m", 0.008))
    half_len = 0.5 * float(t.extras.get("skid_length_m", 0.24))
    u = np.array([-np.sin(th), np.cos(th), 0.0])
    v = np.array([np.cos(th), np.sin(th), 0.0])
    c = np.array([x, y, z])
    ends = [
        c + sv * 0.5 * t.gear_spacing_m * v + su * half_len * u for sv in (-1, 1) for su in (-1, 1)
    ]
    half_gap = 0.5 * (t.clamp_gap_m or 0.36)
    if max(abs(e[0]) for e in ends) + r > half_gap - JAW_CLEARANCE_M:
        return False
    cal = w.calibration
    cTp = np.linalg.inv(cal.platform_T_camera)
    K = cal.K_l
    for e in ends:
        pc = cTp[:3, :3] @ e + cTp[:3, 3]
        u_px, v_px = K[0, 0] * pc[0] / pc[2] + K[0, 2], K[1, 1] * pc[1] / pc[2] + K[1, 2]
        if not (10 <= u_px < cal.image_width - 10 and 10 <= v_px < cal.image_height - 10):
            return False
    return True


def settle(w, gear: bool) -> None:
    if gear:
        while w.truth().phase != "landed" and w.t < 8.0:
            w.step(0.005)
        for _ in range(40):  # settle 0.2 s
            w.step(0.005)
    else:
        while w.t < 4.0:
            w.step(0.005)


HELD = "held by the jaws"  # the clamp closes onto the landed gear and holds it


def hold(w) -> None:
    """Close the jaws onto the landed gear (as the service does) and let them hold it."""
    from cormorant.msgs.types import ClampCmd

    w.clamp_command(ClampCmd(stamp=w.t, action="close", target_gap_m=0.05, max_load_n=20.0))
    for _ in range(1200):  # 6 s
        w.step(0.005)


def frame_of(scenario: str, overrides: dict, seed: int, gear: bool, rng=None, held=False):
    """A rendered pair of one seeded world; with ``rng``, a random valid landing."""
    from cormorant.sim import make_world

    for _ in range(50):
        o = dict(overrides)
        if gear and rng is not None:
            o.update(landing(rng))
        w = make_world(scenario, seed=seed, **o)
        settle(w, gear)
        if not gear or rng is None or gear_placement_ok(w):
            break
    if held:
        hold(w)
    left, right = w.render_stereo()
    return w, left, right


def run(frames: int, seed: int) -> dict[str, Row]:
    import cv2
    from cormorant.perception.gear.pipeline import GearPipeline

    rows: dict[str, Row] = {}
    pipes: dict[int, GearPipeline] = {}
    for name, (scenario, over, gear) in CONDITIONS.items():
        row = rows.setdefault(name, Row())
        rng = np.random.default_rng(seed * 1000 + zlib.crc32(name.encode()) % 1000)
        for k in range(frames):
            o = {**over, **net_of(rng)} if name in NETS else over
            w, left, right = frame_of(scenario, o, seed + k, gear, rng, held=name == HELD)
            key = id(type(w))
            if key not in pipes:
                pipes[key] = GearPipeline(w.calibration)
            pipe = pipes[key]
            pipe.set_jaw_gap(w.clamp_status().gap_m)  # what the node hears on the bus
            pipe.forget_track()  # independent frames: each one measured whole
            pipe.process(left, right)  # warm (first-call allocations)
            pipe.forget_track()
            fr = pipe.process(left, right)
            lr, rr = pipe.stereo.rectify(left, right)
            gl, gr = cv2.cvtColor(lr, cv2.COLOR_BGR2GRAY), cv2.cvtColor(rr, cv2.COLOR_BGR2GRAY)
            t0 = time.perf_counter()
            pipe.stereo.sgbm.compute(gl, gr)
            row.sgbm_ms.append((time.perf_counter() - t0) * 1000.0)
            row.ms.append(fr.result.ms)
            row.stages.append(fr.stage_ms)
            row.frames += 1
            r, t = fr.result, w.truth()
            if r.detected:
                row.detected += 1
            elif r.rejected:
                row.rejections.append(r.rejected)
            if r.detected and gear and t.gear_center_m is not None:
                in_sweep = sweep_truth(w)
                row.obstructed += bool(in_sweep)
                row.reported += bool(in_sweep) and bool(r.obstructions)
                row.false_obstruction += not in_sweep and bool(r.obstructions)
                row.center_mm.append(
                    float(np.linalg.norm(np.subtract(r.center_m, t.gear_center_m))) * 1000
                )
                cosang = abs(float(np.dot(r.direction, t.gear_direction)))
                row.dir_deg.append(float(np.degrees(np.arccos(min(1.0, cosang)))))
                row.spacing_mm.append(abs(r.spacing_m - t.gear_spacing_m) * 1000)
    return rows


# -- tracking: landing sequences ------------------------------------------------------------------
TRACK_CONDITIONS = {"clean": "uaav-nominal", "turbid": "uaav-turbid", "bubbles": "uaav-bubbles"}
SEQ_FRAMES = 30  # 1 s at 30 Hz
SEQ_START_M = 0.05  # the sequence starts with the gear's centre this high above the deck


@dataclass
class TrackRow:
    frames: int = 0
    detected: int = 0
    windowed: int = 0
    center_mm: list[float] = field(default_factory=list)  # every detected frame
    landed_mm: list[float] = field(default_factory=list)  # detected frames after touchdown
    ms: list[float] = field(default_factory=list)
    sgbm_ms: list[float] = field(default_factory=list)


def landing_sequence(scenario: str, seed: int, rng: np.random.Generator):
    """A valid random landing (as the table's), then ``SEQ_FRAMES`` pairs at 30 Hz from the
    last ``SEQ_START_M`` of the descent on, through touchdown.

    Returns (calibration, [(left, right, truth, jaw gap in metres)]).
    """
    from cormorant.sim import make_world

    for k in range(50):
        o = landing(rng)
        w = make_world(scenario, seed=seed + 1000 * k, **o)
        settle(w, True)
        if gear_placement_ok(w):
            break
    w = make_world(scenario, seed=seed + 1000 * k, **o)  # the same landing, from the start
    while (c := w.truth().gear_center_platform_m) is None or c[2] > SEQ_START_M:
        w.step(0.005)
    frames = []
    for _ in range(SEQ_FRAMES):
        left, right = w.render_stereo()
        frames.append((left, right, w.truth(), w.clamp_status().gap_m))
        for _ in range(round(FRAME_PERIOD_MS / 5.0)):
            w.step(0.005)
    return w.calibration, frames


def run_tracking(sequences: int, seed: int) -> dict[str, TrackRow]:
    """Each landing sequence through a fresh pipeline, in order (tracking on, the default)."""
    import cv2
    from cormorant.perception.gear.pipeline import GearPipeline

    rows: dict[str, TrackRow] = {}
    for name, scenario in TRACK_CONDITIONS.items():
        row = rows.setdefault(name, TrackRow())
        rng = np.random.default_rng(seed * 7000 + zlib.crc32(name.encode()) % 1000)
        for k in range(sequences):
            calib, frames = landing_sequence(scenario, seed + k, rng)
            pipe = GearPipeline(calib)
            pipe.set_jaw_gap(frames[0][3])
            pipe.process(*frames[0][:2])  # warm (first-call allocations), then start over
            pipe.forget_track()
            for left, right, truth, gap in frames:
                pipe.set_jaw_gap(gap)
                fr = pipe.process(left, right)
                lr, rr = pipe.stereo.rectify(left, right)
                gl, gr = (cv2.cvtColor(x, cv2.COLOR_BGR2GRAY) for x in (lr, rr))
                t0 = time.perf_counter()
                pipe.stereo.sgbm.compute(gl, gr)
                row.sgbm_ms.append((time.perf_counter() - t0) * 1000.0)
                row.ms.append(fr.result.ms)
                row.frames += 1
                row.windowed += fr.window is not None
                if fr.result.detected:
                    row.detected += 1
                    e = float(np.linalg.norm(np.subtract(fr.result.center_m, truth.gear_center_m)))
                    row.center_mm.append(e * 1000.0)
                    if truth.phase != "descending":
                        row.landed_mm.append(e * 1000.0)
            pipe.close()
    return rows


def tracking_table(rows: dict[str, TrackRow]) -> str:
    out = [
        "| condition | frames | detected | measured in a window | centre median / p95 (mm), "
        "all / after touchdown | median ms / frame | pipeline / SGBM (median) | "
        "pipeline / 33 ms |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in list(rows.items()) + [("all", _all_tracks(rows))]:
        pm = float(np.median(r.ms))
        per_frame = float(np.median(np.divide(r.ms, r.sgbm_ms)))  # each beside its own SGBM
        out.append(
            f"| {name} | {r.frames} | {r.detected} | {r.windowed} | "
            f"{_q(r.center_mm, 0.5)} / {_q(r.center_mm, 0.95)}, "
            f"{_q(r.landed_mm, 0.5)} / {_q(r.landed_mm, 0.95)} | {pm:.1f} | {per_frame:.2f} | "
            f"{pm / FRAME_PERIOD_MS:.2f} |"
        )
    return "\n".join(out)


def _all_tracks(rows: dict[str, TrackRow]) -> TrackRow:
    out = TrackRow()
    for r in rows.values():
        out.frames += r.frames
        out.detected += r.detected
        out.windowed += r.windowed
        for k in ("center_mm", "landed_mm", "ms", "sgbm_ms"):
            getattr(out, k).extend(getattr(r, k))
    return out


def _q(v: list[float], q: float) -> str:
    return f"{np.quantile(v, q):.2f}" if v else "-"


def table(rows: dict[str, Row]) -> str:
    out = [
        "| condition | frames | detected | centre median / p95 (mm) | direction median / p95 "
        "(deg) | spacing median / p95 (mm) | obstruction in the sweep: reported / there "
        "(false) | pipeline / SGBM (median) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in rows.items():
        ob = f"{r.reported} / {r.obstructed} ({r.false_obstruction})" if r.detected else "-"
        out.append(
            f"| {name} | {r.frames} | {r.detected} | "
            f"{_q(r.center_mm, 0.5)} / {_q(r.center_mm, 0.95)}"
            f" | {_q(r.dir_deg, 0.5)} / {_q(r.dir_deg, 0.95)} | {_q(r.spacing_mm, 0.5)} / "
            f"{_q(r.spacing_mm, 0.95)} | {ob} | {np.median(np.divide(r.ms, r.sgbm_ms)):.2f} |"
        )
    allc = [v for r in rows.values() for v in r.center_mm]
    if allc:
        out.append(
            f"| all gear frames | {len(allc)} | | {_q(allc, 0.5)} / {_q(allc, 0.95)} | | | | |"
        )
    return "\n".join(out)


CLEAR_WATER = ("clean", "turbid", "bubbles", "held by the jaws")  # no clutter in view


def timing(rows: dict[str, Row]) -> str:
    groups = {
        "without clutter": [r for n, r in rows.items() if n in CLEAR_WATER],
        "with clutter (pebbles, nets, debris)": [
            r for n, r in rows.items() if n not in CLEAR_WATER
        ],
    }
    lines = []
    for label, rs in groups.items():
        ratios = [a / b for r in rs for a, b in zip(r.ms, r.sgbm_ms, strict=True)]
        if ratios:
            pm = float(np.median([v for r in rs for v in r.ms]))
            lines.append(
                f"{label}: {len(ratios)} frames, pipeline / SGBM median {np.median(ratios):.2f}"
                f" (p90 {np.quantile(ratios, 0.9):.2f}), pipeline median {pm:.1f} ms = "
                f"{pm / FRAME_PERIOD_MS:.2f} periods"
            )
    return "\n".join(lines) + "\n" + _timing_all(rows)


def _timing_all(rows: dict[str, Row]) -> str:
    ms = [v for r in rows.values() for v in r.ms]
    sg = [v for r in rows.values() for v in r.sgbm_ms]
    pm, sm = float(np.median(ms)), float(np.median(sg))
    stages = [st for r in rows.values() for st in r.stages]
    names = list(stages[0]) if stages else []
    med = {n: float(np.median([st[n] for st in stages])) for n in names}
    beside = {"mask_2d": " beside depth"}  # runs in a second thread while SGBM runs
    per = ", ".join(f"{n}{beside.get(n, '')} {med[n]:.1f} ms ({med[n] / pm:.0%})" for n in names)
    return (
        f"median time (share of the pipeline) by stage: {per}\n"
        f"pipeline median {pm:.1f} ms/frame, bare SGBM median {sm:.1f} ms/frame (640x480, "
        f"{len(ms)} frames); pipeline / SGBM = {pm / sm:.2f}, pipeline / 33 ms frame period = "
        f"{pm / FRAME_PERIOD_MS:.2f}, SGBM / frame period = {sm / FRAME_PERIOD_MS:.2f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12, help="frames per condition")
    ap.add_argument("--sequences", type=int, default=6, help="landing sequences per condition")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rows = run(args.frames, args.seed)
    print("Independent frames, each measured whole:")
    print(table(rows))
    print()
    print(timing(rows))
    for name, r in rows.items():
        for why in sorted(set(r.rejections))[:3]:
            print(f"  {name}: rejected: {why}")
    if args.sequences > 0:
        print()
        print(f"Landing sequences ({SEQ_FRAMES} frames at 30 Hz each), tracked:")
        tracks = run_tracking(args.sequences, args.seed)
        print(tracking_table(tracks))
        sm = float(np.median(_all_tracks(tracks).sgbm_ms))
        print(f"bare SGBM on these frames: median {sm:.1f} ms ({sm / FRAME_PERIOD_MS:.2f} periods)")


if __name__ == "__main__":
    main()
