"""Reference fields of axially magnetised cylinders and rings from magpylib, for
tests/magpylib_cylinder.rs and tests/magpylib_ring.rs.

Reads JSON from stdin: {"cases": [{"polarization": [Jx, Jy, Jz] (T), "height": m, "position": [..]
(m), "points": [[..], ...] (m), and either "diameter": m (a cylinder) or "outer_diameter": m and
"inner_diameter": m (a ring)}, ...]} and writes {"b": [[[bx, by, bz], ...], ...], "version": "..."}
in tesla. A cylinder is magpylib's Cylinder, a ring its CylinderSegment over the full annulus,
dimension (r1, r2, h, 0, 360); each is built along z (magpylib's axis) and rotated so that its
axis lies along the polarization, which is then axial.
"""
import json
import sys

import magpylib as magpy
import numpy as np
from scipy.spatial.transform import Rotation


def source(case, strength, rotation):
    placed = dict(
        polarization=(0.0, 0.0, strength),
        position=case["position"],
        orientation=rotation,
    )
    if "diameter" in case:
        return magpy.magnet.Cylinder(dimension=(case["diameter"], case["height"]), **placed)
    dimension = (
        case["inner_diameter"] / 2.0,
        case["outer_diameter"] / 2.0,
        case["height"],
        0.0,
        360.0,
    )
    return magpy.magnet.CylinderSegment(dimension=dimension, **placed)


request = json.load(sys.stdin)
out = []
for case in request["cases"]:
    j = np.asarray(case["polarization"], dtype=float)
    strength = np.linalg.norm(j)
    rotation, _ = Rotation.align_vectors([j / strength], [[0.0, 0.0, 1.0]])
    b = source(case, strength, rotation).getB(np.asarray(case["points"]))
    out.append(np.asarray(b).reshape(-1, 3).tolist())
json.dump({"b": out, "version": magpy.__version__}, sys.stdout)
