#!/bin/bash
# One rays binary, traversal variants as --wgsl overrides of bvh.wgsl (t = built in, m = bytes as
# exact floats, z = m + module-scope stacks, r = z + top four BLAS stack entries in registers),
# tray_racing beside; bench 269bc73 (bench_h) against HEAD with the raster passes skipped (bench_s).
# Most important first; each step starts only if its expected time fits before the deadline $1.
set -u
O=$OUT; S=$(date +%s); D=${1:-560}
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T; B=.bench_u
for b in rays_n bench_h bench_s tray_harness; do xz -T4 -dc $B/$b.xz > $T/$b & done; wait; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
w() { [ $1 = t ] || echo "--wgsl bvh.wgsl=$B/bvh_$1.wgsl"; }
tray() { st "tray $1"; timeout 40 $T/tray_harness $B/tray.spv $B/tray_count.spv $B/cornell_box.obj 100 tray-cornell,terrain > $O/tray_$1.md 2> $O/tray_$1.err; }
rays() { fits 45 || return; st "rays $1 $2"; timeout 50 $T/rays_n --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 50 --warmup 5 $(w $1) > $O/rays_$1_$2.md 2> $O/rays_$1_$2.err; }
bench() { fits 40 || return; st "bench $1 $2 $3"; timeout 45 $T/bench_$1 --spp 1,16 --frames 20 --bounces 8 $( [ $1 = s ] && w $2 ) > $O/bench_$1_$2_$3.md 2> $O/bench_$1_$2_$3.err; }
tray 1
rays t 1; rays r 1; bench h t 1; bench s t 1; rays t 2; rays r 2; bench s r 1; bench h t 2; bench s t 2
rays z 1; rays m 1
for b in h s; do fits 25 || break; st "small $b"; timeout 25 $T/bench_$b --size 64x36 --spp 1 --frames 100 --bounces 8 > $O/small_$b.md 2> $O/small_$b.err; done
fits 30 && tray 2
st done
cat $O/machine.txt $O/times.txt
for f in $O/tray_*.md $O/rays_*.md; do echo "## $(basename $f)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -4; done
for f in $O/bench_*.md $O/small_*.md; do echo "## $(basename $f)"; grep -E "^\| [0-9]|path_tracer/trace|main_opaque|clustering|converged|raster" $f | head -14; done
