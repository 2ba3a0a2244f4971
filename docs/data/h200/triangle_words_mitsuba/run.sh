#!/bin/bash
# Device run: triangles read as three 128-bit words (bench_t) against whole structs (bench_s2, dfdb312),
# alternating, kernel times, and Mitsuba 3 cuda_ad_rgb in the same call.
set -u
R=$PWD; O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T
for b in bench_s2 bench_t; do xz -dc .bench_t/$b.xz > $T/$b; chmod +x $T/$b; done
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; python3 --version; date -u; } > $O/machine.txt 2>&1
st() { echo "== $1 $(date +%T)" >&2; }
run() { b=$1; n=$2; shift 2; st "$b $n"; timeout 150 $T/$b "$@" > $O/${b}_$n.md 2> $O/${b}_$n.err; }
for i in 1 2; do
  for b in bench_s2 bench_t; do run $b plain_$i --spp 1,16 --frames 20 --bounces 8; done
done
run bench_t kernels --spp 1,16 --frames 20 --bounces 8 --kernel-times
st mitsuba
M=$(mktemp -d) && tar -xJf .bench_t/mitsuba.tar.xz -C $M
PYTHONPATH=$M timeout 240 python3 tools/reference/cornell_throughput.py --variant cuda_ad_rgb --spp 1,16,64 --max-depth 9 --runs 5 --json $O/mitsuba.json > $O/mitsuba.md 2> $O/mitsuba.err
run bench_t plain_3 --spp 1,16 --frames 20 --bounces 8
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt
for f in $O/*.md; do echo "## $(basename $f)"; grep -E "^\| [a-z0-9]" $f | grep -v "static\|path traced\|raster\|^| sum" ; done
tail -3 $O/mitsuba.err
