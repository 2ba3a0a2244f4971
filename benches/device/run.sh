#!/usr/bin/env bash
# Times two builds of the ray and path-tracing benchmarks against each other on the device
# machine, interleaved round by round so that both see the same clocks: `rays` on tray_racing's
# Cornell box and on its 8.4 M-triangle terrain, `bench` on the Cornell box at 1080p, depth 8.
# Needs the kit pack.sh makes (carry `.bench_kit` and `.gl`). Results go under $OUT (the table
# in summary.md, every output in all.tar.gz); the last thing printed is the table.
#
#   bash benches/device/run.sh [ROUNDS]
set -u
rounds=${1:-3}
source "$(dirname "$0")/setup.sh" .bench_kit
obj=.bench_kit/cornell_box.obj
for r in $(seq "$rounds"); do
  for v in before after; do
    stage "rays tray-cornell $v $r"
    timeout 120 "$B/rays-$v" --scenes tray-cornell --tray-cornell "$obj" --iterations 100 \
      --warmup 10 --json "$O/rays_tc_${v}_$r.json" > "$O/rays_tc_${v}_$r.md" 2>/dev/null
    stage "bench $v $r"
    timeout 150 "$B/bench-$v" --spp 1,16 --frames 40 --bounces 8 > "$O/bench_${v}_$r.md" 2>/dev/null
  done
done
for r in $(seq $(( rounds > 2 ? 2 : rounds ))); do
  for v in before after; do
    stage "rays terrain $v $r"
    timeout 200 "$B/rays-$v" --scenes terrain --iterations 100 --warmup 10 \
      --json "$O/rays_t_${v}_$r.json" > "$O/rays_t_${v}_$r.md" 2>/dev/null
  done
done
stage done
python3 "$(dirname "$0")/summary.py" "$O" | tee "$O/summary.md"
# The device returns at most eight files: everything else travels in one archive.
(cd "$O" && tar -czf all.tar.gz --exclude all.tar.gz --exclude summary.md --exclude machine.txt . \
  && find . -maxdepth 1 -type f ! -name all.tar.gz ! -name summary.md ! -name machine.txt -delete)
