#!/bin/bash
# bench at HEAD, headless (render inside App::update) against --pipelined (render world on its
# own thread, as in a windowed app), alternating, with Mitsuba 3 cuda_ad_rgb between; one call.
# Each step starts only if it fits before the deadline $1 (seconds).
set -u
S=$(date +%s); D=${1:-540}
O=$(mktemp -d)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
T=/tmp/pt; mkdir -p $T; B=.bench_p
xz -T4 -dc $B/bench_p.xz > $T/bench && chmod +x $T/bench
M=$(mktemp -d); tar -xJf $B/mitsuba.tar.xz -C $M &
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; lscpu | grep 'Model name'; python3 --version; date -u; } > $O/machine.txt 2>&1
fits() { [ $(( $(date +%s) - S + $1 )) -lt $D ]; }
st() { echo "== $1 $(( $(date +%s) - S )) s" >> $O/times.txt; }
bench() { fits 50 || return; st "bench $1 $2"; timeout 60 $T/bench --spp 1,16 --frames 60 --bounces 8 $( [ $1 = pipelined ] && echo --pipelined ) > $O/bench_$1_$2.md 2> $O/bench_$1_$2.err; }
bench plain 1; bench pipelined 1
wait
if fits 120; then st mitsuba; PYTHONPATH=$M timeout 120 python3 tools/reference/cornell_throughput.py --variant cuda_ad_rgb --spp 1,16 --max-depth 9 --runs 7 --json $O/mitsuba.json > $O/mitsuba.md 2> $O/mitsuba.err; fi
bench plain 2; bench pipelined 2
bench pipelined 3; bench plain 3
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt $O/times.txt
for f in $O/bench_*.md; do echo "## $(basename $f)"; grep -E "^\| [0-9]|path_tracer/trace|converged|raster" $f | head -12; done
echo "## mitsuba"; grep -E "^\|" $O/mitsuba.md | head -8; tail -3 $O/mitsuba.err
