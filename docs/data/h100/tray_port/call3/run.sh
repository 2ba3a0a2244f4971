#!/bin/bash
# tray_racing's shader as Slang compiles it against the same algorithm in WGSL as naga compiles
# it (tray_port.wgsl), in tray_racing's harness, with variants that swap in pieces of our
# traversal (the defs in ../README.md). One call, tray-cornell in two rounds, the terrain once.
# Modules from ../make_spv.sh in .bench_q/spv, with tray.spv, tray_count.spv, tray_harness.xz
# and cornell_box.obj beside them.
set -u
S=$(date +%s); D=${1:-400}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp WGPU_ADAPTER_NAME=nvidia
T=/tmp/pt; mkdir -p $T; B=.bench_q
xz -T4 -dc $B/tray_harness.xz > $T/tray_harness; xz -dc $B/rays.tar.xz | tar -xf - -C $T; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
h() { local v=$1 k=$2 sc=$3 a=$4 b=$5; fits 30 || return; st "harness $v $k $sc"; timeout 30 $T/tray_harness $a $b $B/cornell_box.obj 200 $sc > $O/h_${v}_$k.md 2> $O/h_${v}_$k.err; }
p() { h $1 $2 $3 $B/spv/main_$1_time.spv $B/spv/main_$1_count.spv; }
# Our own kernel before and after the margin change: `rays` of c3a9652 (the 1/16-cell margin) and
# of 19e180d (2^-10), stripped, in rays.tar.xz.
rays() { fits 50 || return; st "rays $1 $2"; timeout 50 $T/rays_$1 --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 100 --warmup 10 > $O/rays_$1_$2.md 2> $O/rays_$1_$2.err; }
h tray 1 tray-cornell $B/tray.spv $B/tray_count.spv
for v in loop node npad nscale ni2f nsel nall stack sn snsel snwt; do p $v 1 tray-cornell; done
h tray 2 tray-cornell $B/tray.spv $B/tray_count.spv
for v in loop node npad nscale ni2f nsel nall stack sn snsel snwt; do p $v 2 tray-cornell; done
h tray 3 tray-cornell,terrain $B/tray.spv $B/tray_count.spv
for v in nall sn snwt; do p $v 3 tray-cornell,terrain; done
rays old 1; rays new 1; rays old 2; rays new 2
h tray 4 tray-cornell,terrain $B/tray.spv $B/tray_count.spv
st done
(cd $O && tar czf $OUT/port.tgz .)
cat $O/machine.txt $O/times.txt | tr '\n' ' '; echo
for f in $O/h_*.md; do echo "## $(basename $f .md) $(grep -h 'image mean' ${f%.md}.err | cut -d' ' -f1,4 | tr '\n' ' ')"; grep -E "^\| [a-z]" $f | grep -v "^| scene" | cut -d'|' -f2,5,6,7,8; done
for f in $O/rays_*.md; do echo "## $(basename $f .md)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -3; done
