"""Reference fields of axially magnetised cylinders from magpylib for tests/magpylib_cylinder.rs.

Reads JSON from stdin: {"cases": [{"polarization": [Jx, Jy, Jz] (T), "diameter": m, "height": m,
"position": [..] (m), "points": [[..], ...] (m)}, ...]} and writes {"b": [[[bx, by, bz], ...], ...],
"version": "..."} in tesla. Each cylinder is built along z (magpylib's axis) and rotated so that
its axis lies along the polarization, which is then axial.
"""
import json
import sys

import magpylib as magpy
import numpy as np
from scipy.spatial.transform import Rotation

request = json.load(sys.stdin)
out = []
for case in request["cases"]:
    j = np.asarray(case["polarization"], dtype=float)
    strength = np.linalg.norm(j)
    axis = j / strength
    rotation, _ = Rotation.align_vectors([axis], [[0.0, 0.0, 1.0]])
    source = magpy.magnet.Cylinder(
        polarization=(0.0, 0.0, strength),
        dimension=(case["diameter"], case["height"]),
        position=case["position"],
        orientation=rotation,
    )
    out.append(np.asarray(source.getB(np.asarray(case["points"]))).reshape(-1, 3).tolist())
json.dump({"b": out, "version": magpy.__version__}, sys.stdout)
