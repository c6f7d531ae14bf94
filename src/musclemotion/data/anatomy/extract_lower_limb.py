"""Write ``lower_limb_frames.json`` from the shared LaiUhlrich2022 extraction (a maintenance
script, not imported by the library).

Usage: ``python extract_lower_limb.py SHARED/data/anatomy [OUT.json]`` (prints the table;
writes OUT.json, default: print only).

Reads ``lower_limb/joints_and_frames.csv`` and ``lower_limb/joint_splines.csv`` (rows of
``source_model = laiuhlrich2022``) and keeps the numbers our lower-limb frames need, in
the model's own right-side body frames (OpenSim: x anterior, y superior, z right,
metres), which ARE our frames: joint locations in parent and child bodies, the joint
axes (the relevant column of each joint's offset rotation, parent == child offset in
every joint used), the walker knee's coupled functions of the knee angle, and the
patellofemoral splines.  Axes are normalised; nothing else is transformed.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

MODEL = "laiuhlrich2022"


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split()]


def _joints(anatomy_dir: Path) -> dict[str, dict[str, str]]:
    with open(anatomy_dir / "lower_limb" / "joints_and_frames.csv", newline="") as fh:
        return {r["joint"]: r for r in csv.DictReader(fh) if r["source_model"] == MODEL}


def _splines(anatomy_dir: Path) -> dict[tuple[str, str], dict[str, str]]:
    with open(anatomy_dir / "lower_limb" / "joint_splines.csv", newline="") as fh:
        return {(r["joint"], r["transform_axis"]): r for r in csv.DictReader(fh)
                if r["source_model"] == MODEL}


def _offset(row: dict[str, str]) -> np.ndarray:
    r = np.array(_floats(row["R_parent_offset_rowmajor"])).reshape(3, 3)
    c = np.array(_floats(row["R_child_offset_rowmajor"])).reshape(3, 3)
    if not np.allclose(r, c, atol=1e-9):
        raise SystemExit(f"{row['joint']}: parent and child offset frames differ")
    return r


def _unit(v: np.ndarray) -> list[float]:
    return [round(float(x), 9) + 0.0 for x in v / np.linalg.norm(v)]


def _poly(row: dict[str, str]) -> list[float]:
    if row["function_type"] != "PolynomialFunction":
        raise SystemExit(f"{row['joint']} {row['transform_axis']}: not a polynomial")
    return _floats(row["knot_y_or_parameters"].split("first)")[1])


def build(anatomy_dir: Path) -> dict[str, object]:
    """The table (see the module docstring)."""
    j = _joints(anatomy_dir)
    sp = _splines(anatomy_dir)
    knee = j["walker_knee_r"]
    r_knee = _offset(knee)
    ankle, sub, mtp = j["ankle_r"], j["subtalar_r"], j["mtp_r"]
    pat = j["patellofemoral_r"]
    knots = _floats(sp[("patellofemoral_r", "rotation1")]["knot_x"])
    for ax in ("translation1", "translation2"):
        if _floats(sp[("patellofemoral_r", ax)]["knot_x"]) != knots:
            raise SystemExit("patella splines on different knots")
    if [float(v) for v in sp[("patellofemoral_r", "rotation1")]["axis_in_parent_offset_frame"]
            .split()] != [0.0, 0.0, 1.0]:
        raise SystemExit("patella rotation is not about z")
    tz = float(sp[("patellofemoral_r", "translation3")]["knot_y_or_parameters"].split()[1])
    axes_k = {a: [float(v) for v in sp[("walker_knee_r", a)]["axis_in_parent_offset_frame"]
                  .split()] for a in ("rotation1", "rotation2", "rotation3", "translation1",
                                      "translation2", "translation3")}
    if axes_k["rotation1"] != [1.0, 0.0, 0.0] or [axes_k[f"translation{i}"]
                                                  for i in (1, 2, 3)] != np.eye(3).tolist():
        raise SystemExit("walker knee axes are not the ones this table assumes")
    return {
        "description": (
            "Lower-limb joint centres and axes in the LaiUhlrich2022 body frames, which are "
            "our frames (RIGHT leg; OpenSim axes: +x anterior, +y superior, +z to the right; "
            "metres; at the model's default pose every body frame is parallel to the "
            "pelvis frame). Bodies: pelvis (origin mid-sagittal at about the ASIS level), "
            "femur (origin at the hip centre), patella, tibia (origin near the knee centre), "
            "talus (origin at the ankle centre), calcaneus (= calcn_r, origin at the "
            "subtalar joint), toes (origin at the MTP joint). Written by "
            "extract_lower_limb.py from the shared extraction."),
        "citation": (
            "LaiUhlrich2022.osim (stanfordnmbl/opencap-core @d5a5258, file @406efae; "
            "Apache-2.0): Rajagopal et al. 2016 (IEEE TBME 63:2068), Lai et al. 2017 (Ann "
            "Biomed Eng 45:2762), Uhlrich et al. 2022 (Sci Rep 12:9842); values as "
            "extracted in shared/data/anatomy/lower_limb/joints_and_frames.csv and "
            "joint_splines.csv."),
        "hip_in_pelvis": _floats(j["hip_r"]["location_in_parent_m"]),
        "knee_in_femur": _floats(knee["location_in_parent_m"]),
        "knee_in_tibia": _floats(knee["location_in_child_m"]),
        "knee_offset_rotation": (np.round(r_knee, 9) + 0.0).tolist(),
        "knee_axis_in_femur": _unit(r_knee[:, 0]),
        "knee_translation_poly": [_poly(sp[("walker_knee_r", f"translation{i}")])
                                  for i in (1, 2, 3)],
        "knee_rotation2_poly": _poly(sp[("walker_knee_r", "rotation2")]),
        "knee_rotation3_poly": _poly(sp[("walker_knee_r", "rotation3")]),
        "knee_translation_note": (
            "polynomials of knee_angle_r (rad, highest order first); translations along "
            "the axes of the knee offset frame (knee_offset_rotation, columns in femur); "
            "rotation2 about offset z after rotation1 = knee angle about offset x, "
            "rotation3 about y (applied as a turn of the tibia about its knee -> ankle line; "
            "rotation2 not applied)"),
        "patella_in_femur": _floats(pat["location_in_parent_m"]),
        "patella_knots_rad": knots,
        "patella_rotation_z_rad": _floats(sp[("patellofemoral_r", "rotation1")]
                                          ["knot_y_or_parameters"]),
        "patella_translation_x_m": _floats(sp[("patellofemoral_r", "translation1")]
                                           ["knot_y_or_parameters"]),
        "patella_translation_y_m": _floats(sp[("patellofemoral_r", "translation2")]
                                           ["knot_y_or_parameters"]),
        "patella_translation_z_m": tz,
        "patella_note": ("SimmSpline knots of knee_angle_r_beta (= knee_angle_r by the "
                         "model's coupler constraint); patella origin in femur = "
                         "patella_in_femur + (tx, ty, tz), rotation Rz(rz)"),
        "ankle_in_tibia": _floats(ankle["location_in_parent_m"]),
        "ankle_axis_in_tibia": _unit(_offset(ankle)[:, 2]),
        "subtalar_in_talus": _floats(sub["location_in_parent_m"]),
        "subtalar_axis_in_talus": _unit(_offset(sub)[:, 2]),
        "mtp_in_calcaneus": _floats(mtp["location_in_parent_m"]),
        "mtp_axis_in_calcaneus": _unit(_offset(mtp)[:, 2]),
        "toe_direction_in_toes": [1.0, 0.0, 0.0],
        "toe_direction_note": ("the toes run along +x of toes_r (the model's EDL/EHL "
                               "insertions lie at x 0.044-0.056 m, y ~0)"),
        "pelvis_in_thorax_estimate": [0.0, -0.50, 0.0],
        "pelvis_in_thorax_note": (
            "ESTIMATE, no permissive model joins the two: the LaiUhlrich2022 pelvis origin "
            "stands 0.93 m above the ground, the jugular notch (thorax origin) at about "
            "0.818 x stature (Drillis & Contini 1966) = 1.43 m for 1.75 m; frames "
            "parallel at rest. Used only for the model-size rest length of muscles that "
            "join the two (their size factor)"),
    }


def main(argv: list[str]) -> int:
    table = build(Path(argv[0]))
    text = json.dumps(table, indent=1)
    print(text)
    if len(argv) > 1:
        Path(argv[1]).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
