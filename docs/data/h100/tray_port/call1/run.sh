#!/bin/bash
# tray_racing's shader as Slang compiles it against the same algorithm in WGSL as naga compiles
# it (tray_port.wgsl), in tray_racing's harness, with variants that swap in pieces of our
# traversal (those did not run in this call: each harness run built the terrain for 20 s). One call.
set -u
S=$(date +%s); D=${1:-400}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp WGPU_ADAPTER_NAME=nvidia
T=/tmp/pt; mkdir -p $T; B=.bench_q
for b in tray_harness; do xz -T4 -dc $B/$b.xz > $T/$b & done; wait; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
st stats
h() { fits 30 || return; local v=$1 k=$2 a=$3 b=$4; st "harness $v $k"; timeout 30 $T/tray_harness $a $b $B/cornell_box.obj 200 tray-cornell,terrain > $O/h_${v}_$k.md 2> $O/h_${v}_$k.err; }
p() { h $1 $2 $B/spv/main_$1_time.spv $B/spv/main_$1_count.spv; }
h tray 1 $B/tray.spv $B/tray_count.spv
p loop 1; p ctl 1; p dont 1; p unr 1; p unroll 1; p opt 1; p node 1; p stack 1; p shell 1; p all 1; p allctl 1
h tray 2 $B/tray.spv $B/tray_count.spv
p loop 2; p ctl 2; p unroll 2; p allctl 2
h tray 3 $B/tray.spv $B/tray_count.spv
st done
(cd $O && tar czf $OUT/port.tgz .)
cat $O/machine.txt $O/times.txt
for f in $O/h_*.md; do echo "## $(basename $f .md) $(grep -h 'image mean' ${f%.md}.err | tr '\n' ' ')"; grep -E "^\| [a-z]" $f | grep -v "^| scene" | cut -d'|' -f2,5,6,7,8; done
