#!/usr/bin/env bash
# Packs the real-time kit that realtime.sh uses into .rt_kit/ (git-excluded), and the Vulkan
# loader packages into .gl/ as pack.sh does: the `realtime` binary, `bench` of this build and of
# a baseline (for the progressive mode's speed, before and after), stripped and xz-compressed,
# and the helmet scene with its sky.
#
#   benches/device/pack-realtime.sh BASE_BENCH
#
# BASE_BENCH is the baseline commit's `bench` binary, or a `.xz` of it. Build this commit's
# first: `cargo build --release --example realtime --example bench`. Run from the repository
# root.
set -euo pipefail
base=${1:?usage: benches/device/pack-realtime.sh BASE_BENCH}
bin=${CARGO_TARGET_DIR:-target}/release/examples
for d in .rt_kit .gl; do
  grep -qxF "/$d/" .git/info/exclude 2>/dev/null || echo "/$d/" >> .git/info/exclude
done
mkdir -p .rt_kit/scenes/damaged-helmet .rt_kit/scenes/envmaps
for b in realtime bench; do
  strip -o "/tmp/rt-$b" "$bin/$b"
  xz -9 -T2 -c "/tmp/rt-$b" > ".rt_kit/$b.xz"
done
case $base in
  *.xz) cp "$base" .rt_kit/bench-base.xz ;;
  *) strip -o /tmp/rt-bench-base "$base" && xz -9 -T2 -c /tmp/rt-bench-base > .rt_kit/bench-base.xz ;;
esac
cp ../shared/scenes/damaged-helmet/DamagedHelmet.glb .rt_kit/scenes/damaged-helmet/
cp ../shared/scenes/envmaps/spiaggia_di_mondello_1k.hdr .rt_kit/scenes/envmaps/
bash "$(dirname "$0")/loader.sh"
du -ch .rt_kit .gl | tail -1
