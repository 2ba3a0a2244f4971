#!/bin/bash
# Device run: wavefront path state in structure-of-arrays chunks (bench_s) against whole structs
# (bench_k, 9996feb), alternating, with and without kernel timings.
set -u
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T
for b in bench_k bench_s; do xz -dc .bench_t/$b.xz > $T/$b; chmod +x $T/$b; done
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; } > $O/machine.txt 2>&1
st() { echo "== $1 $(date +%T)" >&2; }
run() { b=$1; n=$2; shift 2; st "$b $n"; timeout 150 $T/$b "$@" > $O/${b}_$n.md 2> $O/${b}_$n.err; }
for i in 1 2; do
  for b in bench_k bench_s; do run $b plain_$i --spp 1,16 --frames 20 --bounces 8; done
done
for b in bench_k bench_s; do run $b kernels --spp 1,16 --frames 20 --bounces 8 --kernel-times; done
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt
for f in $O/*.md; do echo "## $(basename $f)"; grep -E "^\| [a-z0-9]" $f | grep -v "static\|path traced\|raster\|^| sum" ; done
