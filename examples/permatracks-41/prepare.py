#!/usr/bin/env python3
"""Split the shared half of the permatracks-41 recording into what magtrack reads.

The shared rows are the checkerboard half of the recording's 6 x 6 grid (xi + yi even). This
script splits them once more, by the same rule: rows with xi even calibrate, rows with xi odd
are tracked and evaluated against the optical truth. Every height and axis tilt is in both
halves; no row is in both.

With `--held-out FILE` (rows of the same recording, in its own columns, such as the half kept out
of this folder), FILE's rows are tracked and evaluated instead, and every shared row whose pose is
not in FILE calibrates: `prepare.py work --held-out other-half.csv` calibrates on all 324 shared
rows and judges them on the other 324.

Writes into OUT (default: this folder's `work/`):
  calibration.csv  t,x,y,z,hx,hy,hz,<id>_bx,<id>_by,<id>_bz ... (`magtrack calibrate rig`)
  samples.csv      t,sensor,bx,by,bz, one frame per evaluated row (`magtrack track`)
  truth.csv        t,x,y,z,hx,hy,hz for the same frames           (`magtrack evaluate`)
  calibrated.toml  configs/permatracks-41.toml with the rig calibration `calibration.toml`
                   (written by `magtrack calibrate rig`) and its learned noise applied
t is the row's index in the full recording (row = tilt * 216 + height * 36 + yi * 6 + xi), in
seconds, so that a frame names its pose; the recording's three sweeps, one per tilt, begin at
0, 216 and 432 s (`calibrate rig --sweeps "216 s,432 s"`). Standard library only.
"""
import argparse
import csv
import os

# When the recording's second and third sweeps (tilts) begin, s on its clock (t = the row's index):
# `calibrate rig --sweeps "216 s,432 s"`.
SWEEPS = (216, 432)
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


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def key(row):
    """A row's pose on the grid (xi, yi, height, tilt): what names it in the full recording."""
    return grid(row)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", nargs="?", default=os.path.join(HERE, "work"), help="output folder")
    parser.add_argument(
        "--held-out", metavar="FILE",
        help="track these rows instead; the shared rows whose poses are not in FILE calibrate")
    args = parser.parse_args()
    out = args.out
    os.makedirs(out, exist_ok=True)
    rows = read_rows(DATA)
    evaluated = None
    if args.held_out:
        held_out = read_rows(args.held_out)
        evaluated = {key(r) for r in held_out}
        if len(evaluated) < len(held_out):
            raise SystemExit(f"{args.held_out}: a pose appears in more than one row")
        rows = [r for r in rows if key(r) not in evaluated] + held_out
        if len(rows) == len(held_out):
            raise SystemExit(f"{args.held_out}: every shared row's pose is in it, so none is left to calibrate")
    ids = [sensor_id(i) for i in range(SENSORS)]
    fields = [f"{i}_b{c}" for i in ids for c in "xyz"]
    calibration = open(os.path.join(out, "calibration.csv"), "w", newline="")
    samples = open(os.path.join(out, "samples.csv"), "w", newline="")
    truth = open(os.path.join(out, "truth.csv"), "w", newline="")
    cal = csv.writer(calibration)
    smp = csv.writer(samples)
    tru = csv.writer(truth)
    cal.writerow(["t", "x", "y", "z", "hx", "hy", "hz"] + fields)
    smp.writerow(["t", "sensor", "bx", "by", "bz"])
    tru.writerow(["t", "x", "y", "z", "hx", "hy", "hz"])
    counts = [0, 0]
    frames = []
    for row in rows:
        xi, yi, hi, tilt = grid(row)
        if evaluated is None and (xi + yi) % 2:
            raise SystemExit(f"row at grid ({xi}, {yi}) is not in the shared checkerboard half")
        pose = [row[f"mag_{c}0"] for c in "xyz"]
        axis = [float(row[f"mag_m{c}0"]) for c in "xyz"]
        norm = sum(a * a for a in axis) ** 0.5
        axis = [repr(a / norm) for a in axis]
        readings = [row[f"{c}{i}"] for i in range(SENSORS) for c in "xyz"]
        tracked = xi % 2 == 1 if evaluated is None else key(row) in evaluated
        t = tilt * 216 + hi * 36 + yi * 6 + xi
        if not tracked:
            cal.writerow([t] + pose + axis + readings)
            counts[0] += 1
        else:
            frames.append((t, pose, axis, readings))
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
