#!/bin/bash
# Ray benchmark variants against the committed shaders, tray_racing before and after, and the
# driver's register counts, in one call. Steps start only if they fit before $1 s.
set -u
S=$(date +%s); D=${1:-540}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp WGPU_ADAPTER_NAME=nvidia
T=/tmp/pt; mkdir -p $T; B=.bench_r
for b in rays tray_harness pipeline_stats; do xz -T4 -dc $B/$b.xz > $T/$b & done; wait; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
st stats
tray() { fits 40 || return; local p=$1 k=$2 s=; [ $p != 0 ] && s=_p$p; st "tray p$p $k"; TRI_PAD_WORDS=$p timeout 40 $T/tray_harness $B/tray$s.spv $B/tray_count$s.spv $B/cornell_box.obj 200 tray-cornell,terrain > $O/tray_p${p}_$k.md 2> $O/tray_p${p}_$k.err; }
rays() { fits 50 || return; local v=$1 k=$2 b=$3 r=$4; st "rays $v $k"; timeout 50 $T/rays --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 100 --warmup 10 --wgsl bvh.wgsl=$B/$b.wgsl --wgsl ray_bench.wgsl=$B/$r.wgsl > $O/rays_${v}_$k.md 2> $O/rays_${v}_$k.err; }
tray 0 1
rays base 1 bvh_base ray_bench_base
rays sort 1 bvh_base ray_bench_sort
rays compact 1 bvh_base ray_bench_compact
rays base 2 bvh_base ray_bench_base
rays sort 2 bvh_base ray_bench_sort
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt $O/times.txt
head -c 1500 $O/stats.err
sed -e 's#\.bench_r/spv/##' $O/stats.txt | cut -c1-200 | grep -v "^  ir" | head -20
for f in $O/tray_*.md $O/rays_*.md; do echo "## $(basename $f)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -4; done
