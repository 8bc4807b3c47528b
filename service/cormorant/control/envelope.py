"""The docking envelope the page shows: the errors against their tolerances, and go / no-go.

AUV (seed 001): the marker pose gives the relative pose; the docking conditions of eq 6 are
evaluated by the same function the service's guard uses (:func:`cormorant.control.docking.
check_conditions`), so the page cannot disagree with the chart. UAAV (seed 000): the gear's
offset and yaw on the platform against the clamp feasibility of eqs 1-3 (``feasible``, ``phi_m``,
``theta_max_rad``) and the touchdown zone, as the gear pipeline reports them.
"""

from __future__ import annotations

import math
from typing import Any

from cormorant.msgs.types import GearResult, MarkerResult


def auv_envelope(marker: MarkerResult, control_cfg: Any) -> dict[str, Any]:
    if not marker.detected or marker.position_m is None or marker.quaternion_xyzw is None:
        return {"profile": "auv", "go": False, "why": "marker not recognised", "rows": []}
    from cormorant.control.docking import check_conditions
    from cormorant.control.servo import marker_rel_pose

    est = marker_rel_pose(marker.position_m, marker.quaternion_xyzw)
    chk = check_conditions(est, control_cfg)
    rows: list[dict[str, Any]] = [
        {"name": "sway |y_d - y|", "value": abs(chk.dy_m), "limit": chk.r_m, "unit": "m"},
        {"name": "heave |z_d - z|", "value": abs(chk.dz_m), "limit": chk.r_m, "unit": "m"},
        {
            "name": "yaw |e3d - e3|",
            "value": abs(chk.dyaw_deg),
            "limit": float(control_cfg.yaw_tol_deg),
            "unit": "deg",
        },
        {"name": "fitness", "value": marker.fitness, "min": float(control_cfg.fitness_threshold)},
    ]
    for r in rows:
        r["ok"] = r["value"] >= r["min"] if "min" in r else r["value"] < r["limit"]
    go = chk.ok and marker.fitness >= control_cfg.fitness_threshold
    return {
        "profile": "auv",
        "go": go,
        "why": chk.why(),
        "x_m": est.x,
        "rows": rows,
        "stamp": marker.stamp,
    }


def uaav_envelope(gear: GearResult) -> dict[str, Any]:
    if not gear.detected:
        return {"profile": "uaav", "go": False, "why": "gear not seen", "rows": []}
    rows: list[dict[str, Any]] = []
    if gear.phi_m is not None:
        rows.append({"name": "feasibility Phi (eq 3)", "value": gear.phi_m, "limit": 0.0})
        rows[-1]["ok"] = gear.phi_m <= 0.0
        rows[-1]["unit"] = "m"
    if gear.yaw_platform_rad is not None and gear.theta_max_rad is not None:
        rows.append(
            {
                "name": "|theta| skids vs y",
                "value": abs(math.degrees(gear.yaw_platform_rad)),
                "limit": math.degrees(gear.theta_max_rad),
                "unit": "deg",
            }
        )
        rows[-1]["ok"] = rows[-1]["value"] <= rows[-1]["limit"]
    if gear.center_platform_m is not None:
        x, y, z = gear.center_platform_m
        rows.append({"name": "centre x (clamp axis)", "value": x, "unit": "m", "ok": None})
        rows.append({"name": "centre y (along skids)", "value": y, "unit": "m", "ok": None})
        rows.append({"name": "height z", "value": z, "unit": "m", "ok": None})
    rows.append({"name": "in touchdown zone", "value": gear.in_touchdown_zone, "ok": None})
    go = bool(gear.feasible) and gear.in_touchdown_zone
    why = (
        "feasible and in the touchdown zone"
        if go
        else (gear.rejected or ("not feasible" if gear.feasible is False else "outside the zone"))
    )
    return {"profile": "uaav", "go": go, "why": why, "rows": rows, "stamp": gear.stamp}
