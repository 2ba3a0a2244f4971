#!/usr/bin/env bash
# The real-time benchmark on the device machine, in one call (carry .rt_kit and .gl, which
# pack-realtime.sh makes): the real-time mode's GPU times at 1920×1080 (`realtime
# --timing-only`), its quality against references at SIZE, one scene per run so that a run cut
# short keeps the scenes before it, then the progressive mode's speed, this build against the
# baseline (`bench`, 1080p Cornell box). Results under $OUT; the tables print last.
#
#   bash benches/device/realtime.sh [SIZE] [REFERENCE_SPP]
set -u
size=${1:-960x540}
spp=${2:-2048}
source "$(dirname "$0")/setup.sh" .rt_kit
# The device allows 600 s a call: every step gets at most its own limit and what is left of
# BUDGET seconds, so that the tables are always written.
budget=${BUDGET:-540}
start=$(date +%s)
limit() { local left=$(( budget - ($(date +%s) - start) )); echo $(( left < $1 ? (left > 5 ? left : 5) : $1 )); }
progressive() {
  for v in bench-base bench; do
    stage "$v $1"
    timeout "$(limit 90)" "$B/$v" --spp 1,16 --frames 40 --bounces 8 > "$O/progressive_${v}_$1.md" 2>/dev/null
  done
}
# PROGRESSIVE_ONLY=ROUNDS: only the progressive comparison, that many rounds.
if [ -n "${PROGRESSIVE_ONLY:-}" ]; then
  for r in $(seq "$PROGRESSIVE_ONLY"); do progressive "$r"; done
  for f in "$O"/progressive_*.md; do
    printf '%s: ' "$(basename "$f" .md)"
    grep -E '^\| (1|16) \|( [0-9.]+ \|){6}$' "$f" | awk -F'|' '{printf "%s spp %s  ", $2, $5}'
    echo
  done | tee "$O/summary.md"
  exit 0
fi
stage timing
timeout "$(limit 150)" "$B/realtime" --timing-only --timing 1920x1080 --timing-frames 100 \
  --scenes cornell,helmet,lights --scene-dir .rt_kit/scenes --out "$O/timing" > /dev/null 2> "$O/timing.log"
for s in cornell switch helmet lights; do
  stage "quality $s"
  timeout "$(limit 120)" "$B/realtime" --size "$size" --frames 60 --still 24 --reference-spp "$spp" \
    --reference-every 6 --scenes "$s" --scene-dir .rt_kit/scenes --out "$O/$s" > /dev/null 2> "$O/$s.log"
done
progressive 1
stage done
{
  echo "# $(head -2 "$O/machine.txt" | tail -1)"
  echo
  echo "Progressive mode, 1080p Cornell box, depth 8 (GPU ms per spp, base then this build, per round):"
  for f in "$O"/progressive_*.md; do
    printf '%s: ' "$(basename "$f" .md)"
    grep -E '^\| (1|16) \|( [0-9.]+ \|){6}$' "$f" | awk -F'|' '{printf "%s spp %s  ", $2, $5}'
    echo
  done
  echo
  sed -n '/GPU ms per frame/,$p' "$O/timing/summary.md"
  echo
  echo "Denoiser stages (ms):"
  grep "path_tracer/denoise/" "$O/timing/spans.csv" | sed 's|render/path_tracer/denoise/||; s|/elapsed_gpu||' 
  for s in cornell helmet lights switch; do
    echo
    [ -f "$O/$s/summary.md" ] && cat "$O/$s/summary.md" || { echo "$s: no result"; tail -3 "$O/$s.log"; }
  done
} | tee "$O/summary.md"
# The device returns at most eight files: everything else travels in one archive.
(cd "$O" && tar -czf all.tar.gz --exclude all.tar.gz --exclude summary.md --exclude machine.txt . )
find "$O" -mindepth 1 -maxdepth 1 ! -name all.tar.gz ! -name summary.md ! -name machine.txt -exec rm -rf {} +
