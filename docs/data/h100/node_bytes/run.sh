#!/bin/bash
# Our node test with its bytes converted (bvh_i2f.wgsl: src/shaders/bvh.wgsl at bfe7657) against
# the hand-made exact floats it replaced, by `--wgsl` overrides of one `rays` binary (19e180d)
# and one `bench` binary (e9c0d00), beside tray_racing's shader in its harness, in one call.
# Then two forms of the same watertight test without its short-circuit operators, which naga
# lowers to branches: `nosc` (`|` and `&` in its two early-outs) and `flat` (no early-outs:
# everything computed, then one select, and the any-hit exit tested with `&`); and Moller-Trumbore on the same vertices (`mt`, not
# watertight) as the triangle test's ceiling. Each bvh_i2f_X.wgsl is
#   patch -o .bench_r/bvh_i2f_X.wgsl src/shaders/bvh.wgsl docs/data/h100/node_bytes/bvh_i2f_X.patch
# at bfe7657. .bench_r also holds bins.tar.xz (the two binaries, stripped), tray_harness.xz,
# tray.spv, tray_count.spv and cornell_box.obj (../tray_port/README.md).
set -u
S=$(date +%s); D=${1:-330}
O=$OUT/r; mkdir -p $O
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp WGPU_ADAPTER_NAME=nvidia
T=/tmp/pt; mkdir -p $T; B=.bench_r
xz -T4 -dc $B/tray_harness.xz > $T/tray_harness; xz -dc $B/bins.tar.xz | tar -xf - -C $T; chmod +x $T/*
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
w() { [ $1 = base ] || echo --wgsl bvh.wgsl=$B/bvh_$1.wgsl; }
tray() { fits 25 || return; st "tray $1"; timeout 30 $T/tray_harness $B/tray.spv $B/tray_count.spv $B/cornell_box.obj 200 tray-cornell,terrain > $O/tray_$1.md 2> $O/tray_$1.err; echo "tray $1: $(grep -E '^\| [a-z]' $O/tray_$1.md | grep -v '^| scene' | cut -d'|' -f2,6,8 | tr '\n' ' ')"; }
rays() { fits 25 || return; st "rays $1 $2"; timeout 40 $T/rays_new --scenes tray-cornell,terrain --tray-cornell $B/cornell_box.obj --iterations 100 --warmup 10 $(w $1) > $O/rays_$1_$2.md 2> $O/rays_$1_$2.err; echo "rays $1 $2: $(grep -E '^\| [a-z]' $O/rays_$1_$2.md | grep -v '^| scene' | cut -d'|' -f2,10,12 | tr '\n' ' ')"; }
bench() { fits 30 || return; st "bench $1 $2"; timeout 40 $T/bench --spp 1,16 --frames 40 --bounces 8 --static-frames 10 $(w $1) > $O/bench_$1_$2.md 2> $O/bench_$1_$2.err; }
tray 1
for v in base i2f; do rays $v 1; done
tray 2
for v in i2f base; do rays $v 2; done
for v in i2f_flat i2f_nosc i2f_mt; do rays $v 1; done
for v in base i2f; do bench $v 1; done
st done
cat $O/machine.txt $O/times.txt | tr '\n' ' '; echo
for f in $O/tray_*.md; do echo "## $(basename $f .md)"; grep -E "^\| [a-z]" $f | grep -v "^| scene" | cut -d'|' -f2,5,6,7,8; done
for f in $O/rays_*.md; do echo "## $(basename $f .md)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "^| scene" | head -3; done
for f in $O/bench_*.md; do echo "## $(basename $f .md)"; grep -E "^\| [0-9]" $f | head -3; done
