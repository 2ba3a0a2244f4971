#!/bin/bash
# Device run: 53b5e7e's path tracing (bench_t) and ray rates (rays_t) beside Mitsuba 3 cuda_ad_rgb
# and tray_racing's shader, one call.
set -u
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T
for b in bench_t rays_t tray_harness; do xz -dc .bench_t/$b.xz > $T/$b; chmod +x $T/$b; done
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; python3 --version; date -u; } > $O/machine.txt 2>&1
st() { echo "== $1 $(date +%T)" >&2; }
B=.bench_t
run() { b=$1; n=$2; shift 2; st "$b $n"; timeout 150 $T/$b "$@" > $O/${b}_$n.md 2> $O/${b}_$n.err; }
run bench_t plain_1 --spp 1,16 --frames 20 --bounces 8
st mitsuba
M=$(mktemp -d) && tar -xJf $B/mitsuba.tar.xz -C $M
PYTHONPATH=$M timeout 240 python3 tools/reference/cornell_throughput.py --variant cuda_ad_rgb --spp 1,16,64 --max-depth 9 --runs 5 --json $O/mitsuba.json > $O/mitsuba.md 2> $O/mitsuba.err
run bench_t plain_2 --spp 1,16 --frames 20 --bounces 8
st tray; timeout 120 $T/tray_harness $B/tray.spv $B/tray_count.spv $B/cornell_box.obj 200 tray-cornell,terrain > $O/tray.md 2> $O/tray.err
run rays_t 1 --tray-cornell $B/cornell_box.obj --iterations 100 --warmup 10 --json $O/rays_t.json
run bench_t kernels --spp 1,16 --frames 20 --bounces 8 --kernel-times
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt
for f in $O/*.md; do echo "## $(basename $f)"; grep -E "^\| [a-zA-Z0-9]" $f | grep -v "static\|path traced\|raster\|^| sum\|^| scene\|^| spp/frame: " ; done
