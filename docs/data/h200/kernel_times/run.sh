#!/bin/bash
# Device run: per-kernel GPU times of the wavefront path tracer on the Cornell box at 1080p.
set -u
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T
for b in bench_k; do xz -dc .bench_t/$b.xz > $T/$b; chmod +x $T/$b; done
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
st() { echo "== $1 $(date +%T)" >&2; }
run() { n=$1; shift; st $n; timeout 150 $T/bench_k "$@" > $O/$n.md 2> $O/$n.err; }
run plain_1 --spp 1,16 --frames 20 --bounces 8
run kernels_8 --spp 1,16 --frames 20 --bounces 8 --kernel-times
run plain_2 --spp 1,16 --frames 20 --bounces 8
run kernels_1 --spp 16 --frames 20 --bounces 1 --kernel-times
run kernels_3 --spp 16 --frames 20 --bounces 3 --kernel-times
run kernels_8_bsdf --spp 16 --frames 20 --bounces 8 --light-sampling bsdf --kernel-times
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt
for f in $O/*.md; do echo "## $(basename $f)"; grep -E "^\| [a-z0-9]" $f | grep -v "static\|path traced\|raster" ; done
