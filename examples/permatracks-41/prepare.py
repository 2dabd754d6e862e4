#!/usr/bin/env python3
"""Split the shared half of the permatracks-41 recording into what magtrack reads.

The shared rows are the checkerboard half of the recording's 6 x 6 grid (xi + yi even). This
script splits them once more, by the same rule: rows with xi even calibrate, rows with xi odd
are tracked and evaluated against the optical truth. Every height and axis tilt is in both
halves; no row is in both.

Writes into OUT (default: this folder's `work/`):
  calibration.csv  x,y,z,hx,hy,hz,<id>_bx,<id>_by,<id>_bz ...   (`magtrack calibrate rig`)
  samples.csv      t,sensor,bx,by,bz, one frame per evaluated row (`magtrack track`)
  truth.csv        t,x,y,z,hx,hy,hz for the same frames           (`magtrack evaluate`)
  calibrated.toml  configs/permatracks-41.toml with the rig calibration `calibration.toml`
                   (written by `magtrack calibrate rig`) and its learned noise applied
t is the row's index in the full recording (row = tilt * 216 + height * 36 + yi * 6 + xi), in
seconds, so that a frame names its pose. Standard library only.
"""
import csv
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "poses-half.csv")
RIG = os.path.join(HERE, "..", "..", "configs", "permatracks-41.toml")
CALIBRATION = """
# Added by examples/permatracks-41/prepare.py: the calibration learned from calibration.csv.
[[calibration]]
type = "rig"
file = "calibration.toml"
noise = "calibrated"
"""
SENSORS = 41
# The grid's pitch and origin (mm) and the three axis tilts, from the data's README.
PITCH = 30.0
X0, Y0, Z_FAR = 3.0, 13.0, 211.0
TILTS = [(0.02, -0.40, 0.92), (0.02, 0.11, 0.99), (0.00, -0.81, 0.59)]


def sensor_id(i):
    return f"s{i}"


def grid(row):
    x, y, z = (1e3 * float(row[f"mag_{c}0"]) for c in "xyz")
    axis = [float(row[f"mag_m{c}0"]) for c in "xyz"]
    xi, yi = round((x - X0) / PITCH), round((y - Y0) / PITCH)
    hi = round((Z_FAR - z) / PITCH)
    tilt = max(range(3), key=lambda t: sum(a * b for a, b in zip(axis, TILTS[t])))
    return xi, yi, hi, tilt


def main():
    source = sys.argv[2] if len(sys.argv) > 2 else DATA
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "work")
    os.makedirs(out, exist_ok=True)
    with open(source, newline="") as f:
        rows = list(csv.DictReader(f))
    ids = [sensor_id(i) for i in range(SENSORS)]
    fields = [f"{i}_b{c}" for i in ids for c in "xyz"]
    calibration = open(os.path.join(out, "calibration.csv"), "w", newline="")
    samples = open(os.path.join(out, "samples.csv"), "w", newline="")
    truth = open(os.path.join(out, "truth.csv"), "w", newline="")
    cal = csv.writer(calibration)
    smp = csv.writer(samples)
    tru = csv.writer(truth)
    cal.writerow(["x", "y", "z", "hx", "hy", "hz"] + fields)
    smp.writerow(["t", "sensor", "bx", "by", "bz"])
    tru.writerow(["t", "x", "y", "z", "hx", "hy", "hz"])
    counts = [0, 0]
    frames = []
    for row in rows:
        xi, yi, hi, tilt = grid(row)
        if (xi + yi) % 2:
            raise SystemExit(f"row at grid ({xi}, {yi}) is not in the shared checkerboard half")
        pose = [row[f"mag_{c}0"] for c in "xyz"]
        axis = [float(row[f"mag_m{c}0"]) for c in "xyz"]
        norm = sum(a * a for a in axis) ** 0.5
        axis = [repr(a / norm) for a in axis]
        readings = [row[f"{c}{i}"] for i in range(SENSORS) for c in "xyz"]
        if xi % 2 == 0:
            cal.writerow(pose + axis + readings)
            counts[0] += 1
        else:
            frames.append((tilt * 216 + hi * 36 + yi * 6 + xi, pose, axis, readings))
            counts[1] += 1
    for t, pose, axis, readings in sorted(frames):
        for i in range(SENSORS):
            smp.writerow([t, sensor_id(i)] + readings[3 * i : 3 * i + 3])
        tru.writerow([t] + pose + axis)
    for f in (calibration, samples, truth):
        f.close()
    with open(RIG) as f:
        rig = f.read()
    with open(os.path.join(out, "calibrated.toml"), "w") as f:
        f.write(rig.replace('name = "permatracks-41"', 'name = "permatracks-41-calibrated"') + CALIBRATION)
    print(f"{counts[0]} calibration rows, {counts[1]} evaluated frames, in {out}")


if __name__ == "__main__":
    main()
