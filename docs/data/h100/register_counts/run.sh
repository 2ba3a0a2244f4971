#!/bin/bash
# Compiler statistics (VK_KHR_pipeline_executable_properties) of the ray benchmark's pipelines
# from naga (variants m, w, t, n) and of tray_racing's Slang SPIR-V; then the ray benchmark with
# the variants, tray_racing's shader before and after. Steps start only if they fit before $1 s.
#   m: bvh.wgsl at d74b538     n: m, with no ray counting in ray_bench.wgsl
#   w: Möller–Trumbore (tray_racing's form) on our 48-byte triangles
#   c: this commit's rays (counters only in an untimed build), no override
#   t: w, with unpadded child boxes, no exit scaling, no stack clamp, and no ray counting
set -u
S=$(date +%s); D=${1:-540}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T; B=.bench_p
for b in rays_n rays_c tray_harness spv_stats; do xz -T4 -dc $B/$b.xz > $T/$b & done; wait; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
st stats; mkdir -p $O/ir
timeout 120 $T/spv_stats stats --ir $O/ir $B/spv/tray.spv $B/spv/combined_rays_*.spv $B/spv/secondary_rays_mb8.spv $B/spv/primary_rays_mb8.spv $B/spv/wave_*_cb.spv > $O/stats.txt 2> $O/stats.err
tray() { fits 40 || return; st "tray $1"; timeout 40 $T/tray_harness $B/tray.spv $B/tray_count.spv $B/cornell_box.obj 100 tray-cornell,terrain > $O/tray_$1.md 2> $O/tray_$1.err; }
rays() { fits 50 || return; local v=$1 k=$2; shift 2; local bin=rays_n; [ $v = c ] && bin=rays_c; st "rays $v $k"; timeout 50 $T/$bin --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 50 --warmup 5 "$@" > $O/rays_${v}_$k.md 2> $O/rays_${v}_$k.err; }
RN="--wgsl ray_bench.wgsl=$B/ray_bench_n.wgsl"
tray 1
rays m 1 --wgsl bvh.wgsl=$B/bvh_m.wgsl
rays c 1
rays n 1 --wgsl bvh.wgsl=$B/bvh_m.wgsl $RN
rays w 1 --wgsl bvh.wgsl=$B/bvh_w.wgsl
rays t 1 --wgsl bvh.wgsl=$B/bvh_t.wgsl $RN
rays m 2 --wgsl bvh.wgsl=$B/bvh_m.wgsl
rays c 2
rays t 2 --wgsl bvh.wgsl=$B/bvh_t.wgsl $RN
tray 2
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt $O/times.txt
head -c 2500 $O/stats.err
sed -e 's#\.bench_p/spv/##' $O/stats.txt | cut -c1-600 | grep -v "^  ir" | head -40
for f in $O/tray_*.md $O/rays_*.md; do echo "## $(basename $f)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -4; done
