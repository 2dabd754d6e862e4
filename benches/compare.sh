#!/usr/bin/env bash
# Benches this tree beside an earlier revision of it, in one run: the same criterion benches of
# both, built into the same target folder, run in turn (old, new, old, new, ...) so that a machine
# that speeds up or slows down meanwhile weighs on both alike. Prints each bench's median in every
# round and the ratio old / new (above 1: the tree is faster).
#
#   bash benches/compare.sh REVISION [ROUNDS]      # e.g. bash benches/compare.sh 4cca620 5
#
# The benches compared, as bench-target and criterion filter (a regex on the bench's id): the
# solve floor, and whatever else is named in BENCHES (same form, one pair a line).
set -euo pipefail
revision=${1:?usage: bash benches/compare.sh REVISION [ROUNDS]}
rounds=${2:-5}
root=$(cd "$(dirname "$0")/.." && pwd)
benches=${BENCHES:-"solvers ^solve_(3dof/levenberg-marquardt/8|full_state/levenberg-marquardt/5dof)$
tracking ^tracking/warm/
estimators ^estimators/frame-by-frame/"}
work=$root/target/compare
old=$work/tree-$revision
export CRITERION_HOME=$work/criterion
mkdir -p "$work"
rm -rf "$CRITERION_HOME"
# The earlier revision builds in a target folder of its own: cargo fingerprints a workspace member
# by its files' paths within the workspace and their times, so in a shared folder one tree's
# build would pass for the other's. That folder starts as a copy of this tree's, for the
# dependencies, and the revision's every file is touched so that all of its own crates rebuild.
if [ ! -d "$old" ]; then
  git -C "$root" worktree add --detach "$old" "$revision" >/dev/null
  mkdir -p "$work/target"
  [ -d "$root/target/release" ] && cp -r "$root/target/release" "$work/target/"
  (cd "$old" && git ls-files -z | xargs -0 touch)
fi

# The bench targets named in $benches, of the tree at $1 built in target folder $3, copied into
# $work as $2-<target>.
build() {
  local targets=()
  while read -r target _; do
    [ -n "$target" ] && targets+=(--bench "$target")
  done <<<"$benches"
  (cd "$1" && CARGO_TARGET_DIR=$3 cargo bench "${targets[@]}" --no-run --message-format=json 2>/dev/null) |
    python3 -c 'import json, shutil, sys
side, work = sys.argv[1], sys.argv[2]
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["bench"]:
        shutil.copy(m["executable"], work + "/" + side + "-" + m["target"]["name"])' "$2" "$work"
  while read -r target _; do
    [ -z "$target" ] || [ -x "$work/$2-$target" ] ||
      { echo "compare: bench $target of $1 did not build" >&2; exit 1; }
  done <<<"$benches"
}

rm -f "$work"/old-* "$work"/new-*
build "$old" old "$work/target"
build "$root" new "$root/target"

for round in $(seq "$rounds"); do
  while read -r target filter; do
    [ -n "$target" ] || continue
    for side in old new; do
      echo "round $round: $side $target $filter" >&2
      "$work/$side-$target" --bench "$filter" --save-baseline "$side-$round" \
        --warm-up-time 1 --measurement-time 3 >/dev/null 2>&1
    done
  done <<<"$benches"
done

python3 - "$CRITERION_HOME" "$rounds" "$revision" <<'EOF'
import json, os, sys
home, rounds, revision = sys.argv[1], int(sys.argv[2]), sys.argv[3]
medians = {}
for folder, _, files in os.walk(home):
    if "estimates.json" not in files or "benchmark.json" not in files:
        continue
    side, _, round_ = os.path.basename(folder).partition("-")
    # criterion's own "new" (the latest run) besides the rounds saved by name.
    if side not in ("old", "new") or not round_.isdigit():
        continue
    with open(os.path.join(folder, "benchmark.json")) as f:
        name = json.load(f)["full_id"]
    with open(os.path.join(folder, "estimates.json")) as f:
        median = json.load(f)["median"]["point_estimate"]
    medians.setdefault(name, {})[(side, int(round_))] = median
print(f"| bench | {revision} (us, each round) | this tree (us) | ratio, each round | median ratio |")
print("|---|---|---|---|---|")
for name in sorted(medians):
    m = medians[name]
    both = [r for r in range(1, rounds + 1) if ("old", r) in m and ("new", r) in m]
    old = " / ".join(f"{m['old', r] / 1e3:.2f}" for r in both)
    new = " / ".join(f"{m['new', r] / 1e3:.2f}" for r in both)
    ratio = " / ".join(f"{m['old', r] / m['new', r]:.2f}" for r in both)
    ratios = sorted(m["old", r] / m["new", r] for r in both)
    middle = (ratios[(len(ratios) - 1) // 2] + ratios[len(ratios) // 2]) / 2
    print(f"| {name} | {old} | {new} | {ratio} | {middle:.2f} |")
EOF
