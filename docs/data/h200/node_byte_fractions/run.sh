#!/bin/bash
# The CWBVH node test's bytes as 1 + byte/256 in the top mantissa bits (bvh_f.wgsl) against the
# bytes as exact floats minus 2^23 (bvh_m.wgsl, the built-in one at ace2027): one rays binary
# (4acc717) with --wgsl, alternating, twice, tray_racing's shader before and after; then path
# tracing with the two (bench 6c8cbbd), twice each. Steps start only if they fit before $1 s.
set -u
S=$(date +%s); D=${1:-540}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T; B=.bench_p
for b in rays_n bench_p tray_harness; do xz -T4 -dc $B/$b.xz > $T/$b & done; wait; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
tray() { fits 40 || return; st "tray $1"; timeout 40 $T/tray_harness $B/tray.spv $B/tray_count.spv $B/cornell_box.obj 100 tray-cornell,terrain > $O/tray_$1.md 2> $O/tray_$1.err; }
rays() { fits 50 || return; st "rays $1 $2"; timeout 50 $T/rays_n --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 50 --warmup 5 --wgsl bvh.wgsl=$B/bvh_$1.wgsl > $O/rays_$1_$2.md 2> $O/rays_$1_$2.err; }
bench() { fits 40 || return; st "bench $1 $2"; timeout 45 $T/bench_p --spp 1,16 --frames 40 --bounces 8 --static-frames 10 --wgsl bvh.wgsl=$B/bvh_$1.wgsl > $O/bench_$1_$2.md 2> $O/bench_$1_$2.err; }
tray 1
rays m 1; rays f 1; rays m 2; rays f 2
bench m 1; bench f 1; bench m 2; bench f 2
tray 2
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt $O/times.txt
for f in $O/tray_*.md $O/rays_*.md; do echo "## $(basename $f)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -4; grep -c replaced ${f%.md}.err; done
for f in $O/bench_*.md; do echo "## $(basename $f)"; grep -E "^\| (1|16) \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \|" $f | head -2; done
