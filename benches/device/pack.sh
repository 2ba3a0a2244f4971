#!/usr/bin/env bash
# Packs the device kit that run.sh uses into .bench_kit/ and .gl/ at the repository root (both
# git-excluded): the `rays` and `bench` binaries of two builds, stripped and xz-compressed,
# tray_racing's Cornell box, and the Vulkan loader packages a bare GPU machine lacks.
#
#   benches/device/pack.sh BEFORE_DIR AFTER_DIR
#
# Each DIR holds `rays` and `bench` as cargo builds them (`cargo build --release --example rays
# --example bench`, then $CARGO_TARGET_DIR/release/examples/); build the two commits one after
# the other and copy each pair out. Run from the repository root.
set -euo pipefail
before=${1:?usage: benches/device/pack.sh BEFORE_DIR AFTER_DIR}
after=${2:?usage: benches/device/pack.sh BEFORE_DIR AFTER_DIR}
for d in .bench_kit .gl; do
  grep -qxF "/$d/" .git/info/exclude 2>/dev/null || echo "/$d/" >> .git/info/exclude
done
mkdir -p .bench_kit
for v in before after; do
  dir=$before; [ "$v" = after ] && dir=$after
  for b in rays bench; do
    strip -o "/tmp/$b-$v" "$dir/$b"
    xz -9 -T2 -c "/tmp/$b-$v" > ".bench_kit/$b-$v.xz"
  done
done
cp ../shared/scenes/tray-cornell/cornell_box.obj .bench_kit/
bash "$(dirname "$0")/loader.sh"
du -ch .bench_kit .gl | tail -1
