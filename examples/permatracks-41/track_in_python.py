#!/usr/bin/env python3
"""The real board's worked example from Python (docs/python.md): load the rig, calibrate it from
half of the shared rows, track the other half, and plot the error per height against the optical
truth. The same split as prepare.py (rows with an even grid column calibrate, odd ones are
tracked), the same calibration as docs/calibration.md's commands, so the same numbers.

    .venv/bin/python examples/permatracks-41/track_in_python.py [OUT]   # default: ./permatracks-python

Writes OUT/calibration.toml, OUT/poses.npz (the tracked poses' columns) and
OUT/error_per_height.png, and prints the table per height.
"""
import csv
import pathlib
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import magtrack

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from prepare import SENSORS, SWEEPS, grid  # noqa: E402  (the split's one definition)

RIG = HERE.parent.parent / "configs" / "permatracks-41.toml"
ESTIMATE = ["sensor_field", "strength", "magnet_offset", "board_height", "direction", "scale", "row_field"]


def unit(axis):
    # As prepare.py normalises it, so that the rows are the CLI's to the bit.
    norm = sum(a * a for a in axis) ** 0.5
    return [a / norm for a in axis]


def main():
    out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "permatracks-python")
    out.mkdir(parents=True, exist_ok=True)
    with open(HERE / "poses-half.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    calibration, evaluated = [], []
    for row in rows:
        xi, yi, hi, tilt = grid(row)
        pose = [float(row[f"mag_{c}0"]) for c in "xyz"]
        axis = unit([float(row[f"mag_m{c}0"]) for c in "xyz"])
        readings = np.array([[float(row[f"{c}{i}"]) for c in "xyz"] for i in range(SENSORS)])
        t = tilt * 216 + hi * 36 + yi * 6 + xi  # the row's index, in seconds
        if xi % 2 == 0:
            calibration.append((pose, axis, readings, t))
        else:
            evaluated.append((t, hi, pose, axis, readings))
    evaluated.sort(key=lambda e: e[0])

    rig = magtrack.Rig.load(RIG)
    positions = np.array([c[0] for c in calibration])
    axes = np.array([c[1] for c in calibration])
    readings = np.array([c[2] for c in calibration])
    t_ns = np.array([c[3] for c in calibration], dtype=np.int64) * 1_000_000_000
    sweeps = np.array(SWEEPS, dtype=np.int64) * 1_000_000_000
    result = magtrack.calibrate_rig(rig, positions, readings, axes=axes, estimate=ESTIMATE,
                                    averaged=1, learn_noise=True, out=out / "calibration.toml",
                                    t_ns=t_ns, sweeps=sweeps)
    print(f"calibrated from {len(calibration)} rows: moment {result['strength']:.3f} A m^2, "
          f"chips {-1e3 * result['sensors'][0]['position_offset'][2]:.1f} mm below the drawing")
    calibrated = magtrack.Rig.from_toml(
        RIG.read_text() + '\n[[calibration]]\ntype = "rig"\nfile = "calibration.toml"\nnoise = "calibrated"\n',
        str(out / "calibrated.toml"),
    )

    # One frame per evaluated row, its time the row's index in seconds (as prepare.py writes it).
    t_ns = np.repeat(np.array([e[0] for e in evaluated], dtype=np.int64) * 1_000_000_000, SENSORS)
    sensor = np.tile(np.arange(SENSORS), len(evaluated))
    field = np.concatenate([e[4] for e in evaluated])
    poses = magtrack.track(calibrated, t_ns, sensor, field)
    np.savez(out / "poses.npz", **poses)

    truth = np.array([e[2] for e in evaluated])
    truth_axis = np.array([e[3] for e in evaluated])
    estimate = np.c_[poses["x"], poses["y"], poses["z"]]
    axis = np.c_[poses["hx"], poses["hy"], poses["hz"]]
    error = np.linalg.norm(estimate - truth, axis=1)
    angle = np.degrees(np.arccos(np.clip(np.sum(axis * truth_axis, axis=1), -1, 1)))
    converged = np.char.startswith(poses["status"].astype(str), "converged")
    heights = np.array([e[1] for e in evaluated])
    print(f"{'height':>8} {'frames':>7} {'converged':>10} {'RMS position':>13} {'RMS axis':>9}")
    table = []
    for hi in sorted(set(heights), reverse=True):
        k = heights == hi
        cm = round((211 - 30 * hi) / 10)
        rms = 1e3 * np.sqrt(np.mean(error[k] ** 2))
        rms_axis = np.sqrt(np.mean(angle[k] ** 2))
        table.append((cm, rms, rms_axis))
        print(f"{cm:>5} cm {k.sum():>7} {100 * converged[k].mean():>9.1f}% {rms:>10.2f} mm {rms_axis:>5.2f} deg")

    figure, left = plt.subplots(figsize=(6, 4))
    cms = [t[0] for t in table]
    left.plot(cms, [t[1] for t in table], "o-", label="RMS position error (mm)")
    left.plot(cms, [t[2] for t in table], "s--", label="RMS axis error (deg)")
    left.set_xlabel("height above the board (cm)")
    left.set_title("permatracks-41: tracked frames against the optical truth")
    left.legend()
    left.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(out / "error_per_height.png", dpi=120)
    print(f"wrote {out / 'calibration.toml'}, {out / 'poses.npz'} and {out / 'error_per_height.png'}")


if __name__ == "__main__":
    main()
