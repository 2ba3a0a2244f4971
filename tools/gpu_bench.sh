#!/bin/bash
# Every GPU figure of docs/BENCHMARKS.md in one run, on a machine with a GPU but no network and no
# Rust toolchain: the packed example binaries (rays, bench, convergence), then Mitsuba 3
# cuda_ad_rgb from its wheels. Results go under $OUT (default ./gpu_bench_out).
#
# Packing, where the project builds (from the repository root):
#   cargo build --release --examples
#   mkdir -p pack && for b in rays bench convergence; do
#     strip -o /tmp/$b $CARGO_TARGET_DIR/release/examples/$b && xz -9 -c /tmp/$b > pack/$b.xz; done
#   cp ../shared/scenes/cornell-box-gltf/CornellBox.glb ../shared/scenes/tray-cornell/cornell_box.obj pack/
#   cp /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf pack/   # for the convergence plot
#   pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
#     --platform manylinux_2_28_x86_64 -d wheels mitsuba==3.9.1 drjit==1.5.0
#   then unzip both wheels into one folder, keep the cuda_ad_rgb and scalar_rgb variants and the
#   plugins the scenes use (area bitmap box constant cube diffuse hdrfilm independent merge path
#   perspective point rectangle sphere spot srgb ...), drop *.pyi, and tar -cJf pack/mitsuba.tar.xz it.
# Optional: pack/*.deb (a Vulkan loader, unpacked into / when the machine has none).
#
# Run: PACK=pack bash tools/gpu_bench.sh   (SKIP_OURS=1 or SKIP_MITSUBA=1 to run one half)
set -u
R=$PWD
PACK=${PACK:-pack}
OUT=${OUT:-$R/gpu_bench_out}
mkdir -p "$OUT"
for f in "$PACK"/*.deb; do [ -f "$f" ] && dpkg -x "$f" /; done
ldconfig 2>/dev/null
if [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
  export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
  export __EGL_VENDOR_LIBRARY_FILENAMES=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
fi
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
# The convergence plot's labels need a TTF; GPU machines often have no fonts.
[ -f "$PACK/DejaVuSans.ttf" ] && export CONVERGENCE_FONT=$R/$PACK/DejaVuSans.ttf
B=$(mktemp -d)
for b in rays bench convergence; do xz -dc "$PACK/$b.xz" > "$B/$b" && chmod +x "$B/$b"; done
{ nvidia-smi --query-gpu=name,driver_version,clocks.max.sm --format=csv; nproc; python3 --version; } > "$OUT/machine.txt" 2>&1
S=$R/$PACK/CornellBox.glb
F=$R/tests/fixtures/reference/cornell_box_64.exr
stage() { echo "== $1 $(date +%T)" >&2; }
if [ "${SKIP_OURS:-0}" != 1 ]; then
  stage rays; timeout 240 "$B/rays" --tray-cornell "$R/$PACK/cornell_box.obj" --json "$OUT/rays.json" > "$OUT/rays.md" 2> "$OUT/rays.err"
  stage bench8; "$B/bench" --spp 1,4,16 --frames 40 --bounces 8 > "$OUT/bench8.md" 2> "$OUT/bench8.err"
  stage bench1; "$B/bench" --spp 1,16 --frames 40 --bounces 1 > "$OUT/bench1.md" 2> "$OUT/bench1.err"
  for rr in 3 5 0; do
    stage conv$rr
    timeout 150 "$B/convergence" --scene "$S" --reference "$F" --max-spp 16384 --rr-depth $rr \
      --label ours-rr$rr --mitsuba docs/data/h100/mitsuba_cuda_cornell_box_64.csv --out-dir "$OUT/rr$rr" > "$OUT/conv_rr$rr.md" 2> "$OUT/conv_rr$rr.err"
  done
fi
if [ "${SKIP_MITSUBA:-0}" != 1 ]; then
  stage mitsuba
  M=$(mktemp -d) && tar -xJf "$PACK/mitsuba.tar.xz" -C "$M"
  export PYTHONPATH=$M
  # The fixture's JSON names the scene as ../shared/scenes/... from the repository root.
  mkdir -p ../shared/scenes/cornell-box-gltf && cp -n "$S" ../shared/scenes/cornell-box-gltf/ 2>/dev/null
  timeout 200 python3 tools/reference/cornell_throughput.py --variant cuda_ad_rgb --spp 1,4,64 \
    --max-depth 8,9 --runs 5 --json "$OUT/mitsuba_cornell.json" > "$OUT/mitsuba_cornell.md" 2> "$OUT/mitsuba_cornell.err"
  stage mitsuba-conv
  timeout 200 python3 tools/reference/convergence.py --variant cuda_ad_rgb --max-spp 16384 \
    --csv "$OUT/mitsuba_cuda_cornell_box_64.csv" > "$OUT/mitsuba_conv.md" 2> "$OUT/mitsuba_conv.err"
fi
stage done
cat "$OUT/machine.txt"
for f in rays bench8 bench1 mitsuba_cornell; do [ -f "$OUT/$f.md" ] && cat "$OUT/$f.md"; done
for f in conv_rr3 conv_rr5 conv_rr0 mitsuba_conv; do [ -f "$OUT/$f.md" ] && tail -n 8 "$OUT/$f.md"; done
