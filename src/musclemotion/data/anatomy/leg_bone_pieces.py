"""Writes the leg bones' ``pieces`` (landmark estimates) into ``bone_profiles.json``
beside the measured arm profiles: ``python leg_bone_pieces.py`` (numpy only).

Frames: the right-side LaiUhlrich2022 body frames (x anterior, y superior, z lateral;
metres): pelvis (both halves, side ""), femur (origin at the hip centre), patella, tibia
(origin at the knee), talus (ankle), calcaneus (heel), toes (MTP).  Pieces sit at the
model's joint centres and muscle attachment points (numbers from
../shared/data/anatomy/lower_limb, see its README), radii are typical adult values.
"""

import json
from pathlib import Path

import numpy as np

p = Path(__file__).resolve().parent / "bone_profiles.json"
d = json.loads(p.read_text())

def ell(c, r=None, axes=None):
    if axes is None:
        r = [r] * 3 if np.isscalar(r) else r
        axes = np.diag(r)
    return {"type": "ellipsoid", "centre": [round(float(x), 5) for x in c],
            "axes_m": np.round(np.asarray(axes, float), 5).tolist()}

def tube(pts, radii):
    return {"type": "tube", "points_m": np.round(np.asarray(pts, float), 5).tolist(),
            "radii_m": [round(float(x), 5) for x in np.broadcast_to(radii, (len(pts),))]}

def mirror(piece):
    q = json.loads(json.dumps(piece))
    if q["type"] == "ellipsoid":
        q["centre"][2] = -q["centre"][2]
        q["axes_m"][2] = [-v for v in q["axes_m"][2]]
    else:
        for pt in q["points_m"]:
            pt[2] = -pt[2]
    return q

# pelvis (side "": both halves), pelvis frame of LaiUhlrich2022 (origin between the hips'
# front, x anterior, y up, z right)
asis = np.array([-0.02, 0.0, 0.125])
psis = np.array([-0.14, 0.02, 0.05])
acet_top = np.array([-0.056, -0.05, 0.077])
crest = np.array([-0.085, 0.06, 0.085])
u1 = (asis - psis) / 2                       # the iliac wing's semi-axes and thickness
u2 = (crest - acet_top) / 2
c = 0.5 * ((asis + psis) / 2 + (crest + acet_top) / 2)
n = np.cross(u1, u2)
n = n / np.linalg.norm(n) * 0.008
half = [ell(c, axes=np.column_stack([u1, u2, n])),
        tube([[-0.02, 0.005, 0.127], [-0.04, 0.064, 0.116], [-0.085, 0.058, 0.085],
              [-0.125, 0.045, 0.06], [-0.14, 0.037, 0.045]], 0.009),
        tube([[-0.045, -0.062, 0.08], [-0.024, -0.037, 0.095], [-0.02, 0.004, 0.124]],
             [0.011, 0.01, 0.009]),
        ell([-0.056276, -0.07849, 0.07726], 0.026),
        tube([[-0.058, -0.092, 0.072], [-0.1, -0.125, 0.055]], [0.014, 0.012]),
        tube([[-0.04, -0.085, 0.062], [-0.022, -0.074, 0.012]], [0.011, 0.012]),
        ell([-0.024, -0.076, 0.014], [0.012, 0.016, 0.011]),
        tube([[-0.1, -0.125, 0.055], [-0.045, -0.125, 0.022], [-0.028, -0.1, 0.012]],
             [0.009, 0.008, 0.008])]
pelvis = half + [mirror(q) for q in half] + [
    tube([[-0.13, 0.035, 0.0], [-0.14, -0.01, 0.0], [-0.15, -0.06, 0.0],
          [-0.145, -0.1, 0.0]], [0.036, 0.034, 0.022, 0.01])]
femur = [ell([0, 0, 0], 0.024),
         tube([[0, 0, 0], [-0.008, -0.04, 0.035]], [0.016, 0.017]),
         ell([-0.01, -0.02, 0.045], [0.022, 0.025, 0.014]),
         ell([-0.012, -0.062, 0.02], 0.011),
         ell([-0.02, -0.075, 0.038], [0.012, 0.022, 0.01]),
         tube([[0.006, -0.06, 0.034], [0.008, -0.2, 0.021], [0.0, -0.33, 0.006],
               [-0.005, -0.378, 0.0]], [0.016, 0.015, 0.015, 0.02]),
         ell([-0.006, -0.395, 0.022], [0.026, 0.022, 0.017]),
         ell([-0.006, -0.395, -0.022], [0.026, 0.022, 0.017])]
patella = [ell([-0.003, 0.025, 0.0], [0.009, 0.023, 0.021])]
tibia = [ell([-0.005, -0.025, 0.0], [0.032, 0.022, 0.042]),
         ell([0.021, -0.06, 0.0], [0.011, 0.015, 0.012]),
         tube([[0.0, -0.035, 0.0], [0.004, -0.12, 0.002], [-0.002, -0.3, 0.0],
               [-0.008, -0.38, -0.006]], [0.024, 0.012, 0.011, 0.017]),
         ell([-0.01, -0.405, -0.02], 0.011),
         ell([-0.025, -0.04, 0.035], 0.012),
         tube([[-0.022, -0.05, 0.035], [-0.019, -0.2, 0.026], [-0.02, -0.405, 0.03]],
              [0.008, 0.008, 0.007]),
         ell([-0.02, -0.415, 0.031], 0.01)]
talus = [ell([-0.012, -0.02, 0.002], [0.026, 0.016, 0.018])]
calcaneus = [ell([0.03, 0.03, 0.004], [0.04, 0.022, 0.018]),
             ell([0.085, 0.032, 0.0], [0.025, 0.017, 0.026]),
             ell([0.078, 0.025, -0.02], [0.014, 0.014, 0.012])]
calcaneus += [tube([[x0, 0.03, z0], [0.176, 0.004, z1]], [0.007, 0.008])
              for x0, z0, z1 in ((0.095, -0.02, -0.028), (0.095, -0.008, -0.01),
                                 (0.095, 0.004, 0.008), (0.09, 0.015, 0.02),
                                 (0.068, 0.032, 0.03))]
toes = [tube([[0.0, 0.0, -0.024], [0.06, 0.0, -0.019]], [0.009, 0.007])]
toes += [tube([[0.0, 0.0, z], [0.045, -0.003, z * 1.1]], [0.007, 0.005])
         for z in (-0.008, 0.006, 0.018, 0.028)]
note = ("Estimate, built from landmarks: ellipsoids and tubes placed at the attachment "
        "and joint points of LaiUhlrich2022 (opencap-core, Apache-2.0; Rajagopal et al. "
        "2016, Lai et al. 2017, Uhlrich et al. 2022) in its right-side body frames (x "
        "anterior, y superior, z lateral; metres), radii typical adult values; not "
        "measured from a bone mesh (no permissive leg meshes are in the shared data).")
for name, pieces in (("pelvis", pelvis), ("femur", femur), ("patella", patella),
                     ("tibia", tibia), ("talus", talus), ("calcaneus", calcaneus),
                     ("toes", toes)):
    d["bones"][name] = {"source": note, "pieces": pieces}
extra = (" Bones given as 'pieces' (ellipsoids with semi-axis columns 'axes_m', tubes "
         "through 'points_m' with 'radii_m') are landmark estimates written by "
         "leg_bone_pieces.py, see their 'source'.")
if extra not in d["description"]:
    d["description"] += extra
p.write_text(json.dumps(d, separators=(",", ":")))
