#!/bin/bash
# Speed against error on every scene with a Mitsuba reference, Mitsuba beside us in one run:
# for each fixture, Mitsuba's convergence (tools/reference/convergence.py, independent renders,
# JIT excluded), then the convergence benchmark over all of them with Mitsuba's curves read back
# (--mitsuba-dir), so that each ratio comes from renders made minutes apart on one machine.
#
#   benches/convergence_fixtures.sh OUT_DIR [MAX_SPP] [-- extra convergence options]
#
# Environment: PYTHON (default the venv of tools/reference/README.md), VARIANT (llvm_ad_rgb, or
# cuda_ad_rgb on an NVIDIA machine), BIN (a folder holding the `convergence` and `export` example
# binaries, for machines without cargo; default: cargo run --release --example; without `export`
# there, a fixture rendered from an exported copy needs that copy in place), FIXTURES (the
# references' stems; default every scene fixture but the one-triangle camera check).
# Run from the repository root; the fixtures name their scenes relative to it.
set -eu
OUT=${1:?usage: benches/convergence_fixtures.sh OUT_DIR [MAX_SPP] [-- options]}
MAX_SPP=${2:-1024}
shift $(( $# >= 2 ? 2 : 1 ))
[ "${1:-}" = -- ] && shift
extra=("$@")
PYTHON=${PYTHON:-$HOME/.cache/bevy_path_tracer/mitsuba-venv/bin/python}
VARIANT=${VARIANT:-llvm_ad_rgb}
FIXTURES=${FIXTURES:-cornell_box_64 measured_cornell_box_64 glass_64 veach_mis_96x64 veach_mis_sphere_lights_96x64 env_probe_64 sun_probe_64 flight_helmet_64 damaged_helmet_64}
example() {
  local name=$1; shift
  if [ -n "${BIN:-}" ]; then "$BIN/$name" "$@"; else cargo run --release --quiet --example "$name" -- "$@"; fi
}
mkdir -p "$OUT"
args=()
for f in $FIXTURES; do
  ref=tests/fixtures/reference/$f.exr
  # A reference rendered from an exported copy (the DamagedHelmet, with Bevy's tangents) records
  # the export in front of its command: make the copy again so that Mitsuba reads the same file.
  pre=$("$PYTHON" -c 'import json,sys; c=json.load(open(sys.argv[1]))["command"]; print(c.split(" && ")[0] if " && " in c else "")' "${ref%.exr}.json")
  if [ -n "$pre" ]; then
    eval "export_args=(${pre#cargo run --release --example export -- })"
    if [ -z "${BIN:-}" ] || [ -x "$BIN/export" ]; then
      example export "${export_args[@]}"
    else
      echo "$f: no export binary in $BIN; the exported copy must already be in place ($pre)" >&2
    fi
  fi
  echo "== mitsuba $f $(date +%T)" >&2
  "$PYTHON" tools/reference/convergence.py --variant "$VARIANT" --max-spp "$MAX_SPP" --fixture "$ref" \
    --csv "$OUT/mitsuba_$f.csv" > "$OUT/mitsuba_$f.md"
  args+=(--fixture "$ref")
done
echo "== ours $(date +%T)" >&2
example convergence "${args[@]}" --max-spp "$MAX_SPP" --independent --mitsuba-dir "$OUT" --out-dir "$OUT" "${extra[@]}" | tee "$OUT/convergence.md"
