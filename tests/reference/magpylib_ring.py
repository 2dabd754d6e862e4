"""Reference fields of axially magnetised rings from magpylib for tests/magpylib_ring.rs.

Reads JSON from stdin: {"cases": [{"polarization": [Jx, Jy, Jz] (T), "outer_diameter": m,
"inner_diameter": m, "height": m, "position": [..] (m), "points": [[..], ...] (m)}, ...]} and
writes {"b": [[[bx, by, bz], ...], ...], "version": "..."} in tesla. Each ring is magpylib's
CylinderSegment over the full annulus, dimension (r1, r2, h, 0, 360), built along z and rotated so
that its axis lies along the polarization, which is then axial.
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
    source = magpy.magnet.CylinderSegment(
        polarization=(0.0, 0.0, strength),
        dimension=(
            case["inner_diameter"] / 2.0,
            case["outer_diameter"] / 2.0,
            case["height"],
            0.0,
            360.0,
        ),
        position=case["position"],
        orientation=rotation,
    )
    out.append(np.asarray(source.getB(np.asarray(case["points"]))).reshape(-1, 3).tolist())
json.dump({"b": out, "version": magpy.__version__}, sys.stdout)
