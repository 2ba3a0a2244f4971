#!/bin/bash
# The instance tree skipped when it has one leaf (SINGLE_INSTANCE, rays_s/bench_s), alone and with
# the prepared e (three-word hit record, finish_hit) and x (one-hot watertight axes) changes,
# against 393bc26's shader (m: rays_c, or the new binaries with bvh_m.wgsl), tray_racing before
# and after. Register counts first.
set -u
S=$(date +%s); D=${1:-540}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T; B=.bench_p
for b in rays_c rays_s bench_s tray_harness spv_stats; do xz -T4 -dc $B/$b.xz > $T/$b & done; wait; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
st stats
timeout 120 $T/spv_stats stats $B/spv/*.spv > $O/stats.txt 2> $O/stats.err
tray() { fits 40 || return; st "tray $1"; timeout 40 $T/tray_harness $B/tray.spv $B/tray_count.spv $B/cornell_box.obj 100 tray-cornell,terrain > $O/tray_$1.md 2> $O/tray_$1.err; }
# rays BINARY VARIANT RUN: VARIANT "-" is the binary's own shader
rays() { fits 45 || return; st "rays $1 $2 $3"; local w=(); [ "$2" != - ] && w=(--wgsl bvh.wgsl=$B/bvh_$2.wgsl)
  timeout 45 $T/$1 --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 50 --warmup 5 "${w[@]}" > $O/rays_$1_$2_$3.md 2> $O/rays_$1_$2_$3.err; }
bench() { fits 45 || return; st "bench $1 $2"; timeout 45 $T/bench_s --spp 1,16 --frames 40 --bounces 8 --static-frames 10 --wgsl bvh.wgsl=$B/bvh_$1.wgsl > $O/bench_$1_$2.md 2> $O/bench_$1_$2.err; }
tray 1
rays rays_c - 1; rays rays_s - 1; rays rays_s sex 1; rays rays_s se 1; rays rays_s sx 1; rays rays_s m 1
tray 2
bench m 1; bench s 1; bench sex 1
rays rays_c - 2; rays rays_s - 2; rays rays_s sex 2
bench m 2; bench s 2; bench sex 2
tray 3
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt $O/times.txt
head -c 800 $O/stats.err
sed -e 's#\.bench_p/spv/##' -e 's/\[Binary Size = [0-9]*\] \[Stack Size = 0\] //' -e 's/Register Count/R/; s/Local Memory Size = 687194767/L=/; s/Shared Memory Size/Sh/' $O/stats.txt | cut -c1-200 | head -34
for f in $O/tray_*.md $O/rays_*.md; do echo "## $(basename $f)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -4; done
for f in $O/bench_*.md; do echo "## $(basename $f)"; grep -E "^\| (1|16) \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \|" $f | head -2; done
