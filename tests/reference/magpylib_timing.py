"""How long magpylib takes for the fields `cargo bench --bench field` times, on this machine.

Run with the test setup's Python: `.venv/bin/python tests/reference/magpylib_timing.py`. The
magnets are the bench's: the seed disc (19.05 mm x 3.175 mm, 1.04 A m^2 along z) as magpylib's
`Cylinder` and `Dipole`, and the bench's ring (10 mm x 5 mm bore x 3 mm) as a full
`CylinderSegment`, all at (0.03, -0.02, 0.15) m. Two ways of calling:

- vectorised: one `getB` over 10 000 points 2-40 cm from the magnet, per point;
- one point: one `getB` per point, as a tracker solving frame by frame would call it.

Each figure is the best of several repeats (the least disturbed), printed in ns per point.
"""
import math
import time

import magpylib as magpy
import numpy as np

MU0 = 1.25663706212e-6
MOMENT = 1.04
CENTRE = np.array([0.03, -0.02, 0.15])


def best_of(repeats, call):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return min(times)


def points(count, rng):
    direction = rng.normal(size=(count, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    distance = rng.uniform(0.02, 0.40, size=(count, 1))
    return CENTRE + direction * distance


def sources():
    disc_volume = math.pi * 0.01905**2 / 4 * 0.003175
    ring_volume = math.pi * (0.01**2 - 0.005**2) / 4 * 0.003
    return {
        "dipole": magpy.misc.Dipole(moment=(0, 0, MOMENT), position=CENTRE),
        "cylinder": magpy.magnet.Cylinder(
            polarization=(0, 0, MU0 * MOMENT / disc_volume),
            dimension=(0.01905, 0.003175),
            position=CENTRE,
        ),
        "ring": magpy.magnet.CylinderSegment(
            polarization=(0, 0, MU0 * MOMENT / ring_volume),
            dimension=(0.0025, 0.005, 0.003, 0, 360),
            position=CENTRE,
        ),
    }


def main():
    rng = np.random.default_rng(1)
    many = points(10_000, rng)
    few = points(200, rng)
    print(f"magpylib {magpy.__version__}, numpy {np.__version__}")
    print(f"{'model':<10}{'vectorised, ns/point':>24}{'one point per call, ns':>26}")
    for name, source in sources().items():
        vectorised = best_of(7, lambda: source.getB(many)) / len(many)
        single = best_of(3, lambda: [source.getB(p) for p in few]) / len(few)
        print(f"{name:<10}{vectorised * 1e9:>24.0f}{single * 1e9:>26.0f}")


if __name__ == "__main__":
    main()
