#!/bin/bash
# run.sh's steps, chosen on the command line so that one device call can be short (a machine
# taken back mid-call returns nothing): `D=150 bash run2.sh tray:1 rays:base:1 rays:i2f:1 ...`,
# each step FUNCTION:VARIANT:ROUND, with the files of run.sh in .bench_r. D is the time budget
# in seconds. The results come back as one archive, r.tgz. BINS, RAYS and BENCH name another
# archive of binaries and the two in it (default bins.tar.xz, rays_new, bench).
set -u
S=$(date +%s); D=${D:-230}
O=$OUT/r${TAG:-}; mkdir -p $O
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp WGPU_ADAPTER_NAME=nvidia
T=/tmp/pt; mkdir -p $T; B=.bench_r
xz -T4 -dc $B/tray_harness.xz > $T/tray_harness; xz -dc $B/${BINS:-bins.tar.xz} | tar -xf - -C $T; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
w() { case $1 in base|new|slow|vslow) ;; pon) echo --postpone on;; poff) echo --postpone off;; *) echo ${PP:+--postpone off} --wgsl bvh.wgsl=$B/bvh_$1.wgsl;; esac; }
e() { case $1 in slow) echo BVH_PRESET=slow;; vslow) echo BVH_PRESET=very_slow;; *) echo BVH_PRESET=medium;; esac; }
tray() { fits 25 || return; st "tray $1"; timeout 30 $T/tray_harness $B/tray.spv $B/tray_count.spv $B/cornell_box.obj 200 tray-cornell,terrain > $O/tray_$1.md 2> $O/tray_$1.err; echo "tray $1: $(grep -E '^\| [a-z]' $O/tray_$1.md | grep -v '^| scene' | cut -d'|' -f2,6,8 | tr '\n' ' ')"; }
rays() { fits 25 || return; st "rays $1 $2"; R=${RAYS:-rays_new}; [ $1 = new ] && R=rays_new; env $(e $1) timeout 40 $T/$R --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 100 --warmup 10 $(w $1) > $O/rays_$1_$2.md 2> $O/rays_$1_$2.err; echo "rays $1 $2: $(grep -E '^\| [a-z]' $O/rays_$1_$2.md | grep -v '^| scene' | cut -d'|' -f2,10,12 | tr '\n' ' ')"; }
bench() { fits 30 || return; st "bench $1 $2"; timeout 40 $T/${BENCH:-bench} --spp 1,16 --frames 40 --bounces 8 --static-frames 10 $(w $1) > $O/bench_$1_$2.md 2> $O/bench_$1_$2.err; echo "bench $1 $2: $(grep -E '^\| [0-9]' $O/bench_$1_$2.md | head -2 | cut -d'|' -f2,5 | tr '\n' ' ')"; }
for step in "$@"; do set -- $(echo $step | tr : ' '); "$@"; done
st done
# Only a few files come back from the device, so the results travel as one archive.
trap "tar -czf $OUT/r${TAG:-}.tgz -C $OUT r${TAG:-} && rm -rf $O" EXIT
cat $O/machine.txt $O/times.txt | tr '\n' ' '; echo
for f in $O/tray_*.md; do echo "## $(basename $f .md)"; grep -E "^\| [a-z]" $f | grep -v "^| scene" | cut -d'|' -f2,5,6,7,8; done
for f in $O/rays_*.md; do echo "## $(basename $f .md)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -3; done
for f in $O/bench_*.md; do echo "## $(basename $f .md)"; grep -E "^\| [0-9]" $f | head -3; done
