#!/bin/bash
# bench --sun (a shadow-casting sun over the box) against no sun, pipelined, twice: a traced
# view renders no cascades, a raster one four (Bevy's shadow passes have no GPU span, so the
# frame times tell); then path tracing with the four-register BLAS stack top (bvh_r.wgsl) against the
# built-in traversal, alternating, three runs each. One call; steps start only if they fit
# before the deadline $1 (seconds).
set -u
S=$(date +%s); D=${1:-540}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T; B=.bench_p
xz -T4 -dc $B/bench_p.xz > $T/bench && chmod +x $T/bench
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
run() { n=$1; shift; fits 50 || return; st "$n"; timeout 60 $T/bench --frames 60 --bounces 8 "$@" > $O/$n.md 2> $O/$n.err; }
for k in 1 2; do
  run sun_$k --spp 1 --sun --pipelined
  run nosun_$k --spp 1 --pipelined
done
for k in 1 2 3; do
  run builtin_$k --spp 1,16 --static-frames 20
  run r_$k --spp 1,16 --static-frames 20 --wgsl bvh.wgsl=$B/bvh_r.wgsl
done
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt $O/times.txt
for f in $O/sun_*.md $O/nosun_*.md; do echo "## $(basename $f)"; grep -E "^\| (1|16) \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \||converged \||raster \|" $f | head -4; done
for f in $O/builtin_*.md $O/r_*.md; do echo "## $(basename $f)"; grep -E "^\| (1|16) \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \|" $f | head -2; grep -c 'replaced' $O/$(basename $f .md).err; done
