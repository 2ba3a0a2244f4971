#!/bin/bash
# bench with the compute resolve against --fragment-resolve, each headless (render inside
# App::update) and --pipelined (render world on its own thread, as in a windowed app),
# alternating, with Mitsuba 3 cuda_ad_rgb between; one call.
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
bench() { fits 50 || return; st "bench $1 $2 $3"; timeout 60 $T/bench --spp 1,16 --frames 60 --bounces 8 $( [ $1 = pipelined ] && echo --pipelined ) $( [ $2 = fragment ] && echo --fragment-resolve ) > $O/bench_$1_$2_$3.md 2> $O/bench_$1_$2_$3.err; }
bench plain compute 1; bench pipelined compute 1; bench plain fragment 1; bench pipelined fragment 1
wait
if fits 120; then st mitsuba; PYTHONPATH=$M timeout 120 python3 tools/reference/cornell_throughput.py --variant cuda_ad_rgb --spp 1,16 --max-depth 9 --runs 7 --json $O/mitsuba.json > $O/mitsuba.md 2> $O/mitsuba.err; fi
bench pipelined fragment 2; bench plain fragment 2; bench pipelined compute 2; bench plain compute 2
bench plain compute 3; bench pipelined compute 3; bench plain fragment 3; bench pipelined fragment 3
st done
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt $O/times.txt
for f in $O/bench_*.md; do echo "## $(basename $f)"; grep -E "^\| (1|16) \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \||resolve|converged" $f | head -8; done
echo "## mitsuba"; grep -E "^\|" $O/mitsuba.md | head -8; tail -3 $O/mitsuba.err
