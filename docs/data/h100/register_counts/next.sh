#!/bin/bash
# Register counts (VK_KHR_pipeline_executable_properties) and ray rates of two bvh.wgsl variants
# that carry less state through the traversal, against 393bc26's (bvh_m), tray_racing before and
# after. rays_c is 393bc26's rays (ray counters only in an untimed build).
#   e: the hit record holds t, instance and triangle while traversing; barycentrics and a merged
#      instance's source are worked out once after it (finish_hit)
#   x: the watertight ray's axes as one-hot masks instead of run-time vector indices
#   ex: e and x together
set -u
S=$(date +%s); D=${1:-540}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T; B=.bench_p
for b in rays_c tray_harness spv_stats bench_p; do xz -T4 -dc $B/$b.xz > $T/$b & done; wait; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
st stats
timeout 120 $T/spv_stats stats $B/spv/*.spv > $O/stats.txt 2> $O/stats.err
tray() { fits 40 || return; st "tray $1"; timeout 40 $T/tray_harness $B/tray.spv $B/tray_count.spv $B/cornell_box.obj 100 tray-cornell,terrain > $O/tray_$1.md 2> $O/tray_$1.err; }
rays() { fits 50 || return; st "rays $1 $2"; timeout 50 $T/rays_c --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 50 --warmup 5 --wgsl bvh.wgsl=$B/bvh_$1.wgsl > $O/rays_$1_$2.md 2> $O/rays_$1_$2.err; }
bench() { fits 40 || return; st "bench $1 $2"; timeout 45 $T/bench_p --spp 1,16 --frames 40 --bounces 8 --static-frames 10 --wgsl bvh.wgsl=$B/bvh_$1.wgsl > $O/bench_$1_$2.md 2> $O/bench_$1_$2.err; }
tray 1
rays m 1; rays e 1; rays x 1; rays ex 1
tray 2
bench m 1; bench ex 1; rays m 2; bench m 2; bench ex 2
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt $O/times.txt
head -c 1500 $O/stats.err
sed -e 's#\.bench_p/spv/##' -e 's/\[Binary Size = [0-9]*\] \[Stack Size = 0\] //' $O/stats.txt | cut -c1-300 | head -24
for f in $O/tray_*.md $O/rays_*.md; do echo "## $(basename $f)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -4; done
for f in $O/bench_*.md; do echo "## $(basename $f)"; grep -E "^\| (1|16) \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \|" $f | head -2; done
