#!/bin/bash
# sx (the instance tree skipped for one instance + one-hot watertight axes: the tree at the
# commit after 5fcd186) and k (sx with Woop's permutation by vector selects and a three-float
# shear instead of three row vectors) against m (393bc26's shader), in rays and path tracing,
# tray_racing before and after.
set -u
S=$(date +%s); D=${1:-540}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T; B=.bench_p
for b in rays_s bench_s tray_harness spv_stats; do xz -T4 -dc $B/$b.xz > $T/$b & done; wait; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
st stats
timeout 60 $T/spv_stats stats $B/spv/combined_rays_{m,sx,k}b*.spv $B/spv/wave_trace_{m2,sx,k}cb.spv $B/spv/wave_shade_{m2,sx,k}cb.spv $B/spv/tray.spv > $O/stats.txt 2> $O/stats.err
tray() { fits 40 || return; st "tray $1"; timeout 40 $T/tray_harness $B/tray.spv $B/tray_count.spv $B/cornell_box.obj 100 tray-cornell,terrain > $O/tray_$1.md 2> $O/tray_$1.err; }
rays() { fits 45 || return; st "rays $1 $2"; timeout 45 $T/rays_s --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 50 --warmup 5 --wgsl bvh.wgsl=$B/bvh_$1.wgsl > $O/rays_$1_$2.md 2> $O/rays_$1_$2.err; }
bench() { fits 45 || return; st "bench $1 $2"; timeout 45 $T/bench_s --spp 1,16 --frames 40 --bounces 8 --static-frames 10 --wgsl bvh.wgsl=$B/bvh_$1.wgsl > $O/bench_$1_$2.md 2> $O/bench_$1_$2.err; }
tray 1
rays sx 1; rays k 1; rays m 1
bench m 1; bench sx 1; bench k 1
rays k 2; rays sx 2
bench k 2; bench sx 2; bench m 2
tray 2
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt $O/times.txt
head -c 800 $O/stats.err
sed -e 's#\.bench_p/spv/##' -e 's/\[Binary Size = [0-9]*\] \[Stack Size = 0\] //' -e 's/Register Count/R/; s/Local Memory Size = 687194767/L=/; s/Shared Memory Size/Sh/' $O/stats.txt | cut -c1-200 | head -34
for f in $O/tray_*.md $O/rays_*.md; do echo "## $(basename $f)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -4; done
for f in $O/bench_*.md; do echo "## $(basename $f)"; grep -E "^\| (1|16) \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \|" $f | head -2; done
