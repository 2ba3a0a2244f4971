#!/bin/bash
# Speed against error on the DamagedHelmet on the H100, the one fixture that did not fit beside
# the others: Mitsuba cuda_ad_rgb, then ours, one call. Run from the repository root with this
# folder's files carried as .bench_d: bins.tar.xz (the stripped `convergence` and `export`
# examples, in one archive so that the second compresses against the first), mitsuba.tar.xz (the
# mitsuba 3.9.1 and drjit 1.5.0 wheels as for run.sh, with the plugins listed in README.md
# removed as well), DamagedHelmet.glb (the original, which ours loads and from which `export`
# remakes the copy Mitsuba reads, as the fixture's command says) and DejaVuSans.ttf.xz (the
# plot's font): 50 MB, 60 MB with the tree.
set -u
S=$(date +%s)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
export __EGL_VENDOR_LIBRARY_FILENAMES=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
T=/tmp/pt; mkdir -p $T; C=.bench_d
xz -dc $C/bins.tar.xz | tar -xf - -C $T &
mkdir -p ../shared/scenes/damaged-helmet && cp $C/DamagedHelmet.glb ../shared/scenes/damaged-helmet/
M=$(mktemp -d); tar -xJf $C/mitsuba.tar.xz -C $M &
xz -dc $C/DejaVuSans.ttf.xz > $T/DejaVuSans.ttf
wait; chmod +x $T/*
# The export runs here rather than in convergence_fixtures.sh: on this machine it has crashed on
# exit after writing, so its copy is checked against the CRC its fixture records instead.
mkdir -p $T/x; mv $T/export $T/x/
$T/x/export --gltf ../shared/scenes/damaged-helmet/DamagedHelmet.glb --size 64x64 --out /tmp/dh.glb > /tmp/export.log 2>&1; echo "export rc=$?"
python3 -c "import zlib;print('dh.glb crc32', hex(zlib.crc32(open('/tmp/dh.glb','rb').read())), '(fixture: 0x11c16f1a)')"
O=/tmp/conv; mkdir -p $O
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; python3 --version; echo "binaries of ${BINARY_COMMIT:-unknown}"; } > $O/machine.txt 2>&1
export PYTHONPATH=$M CONVERGENCE_FONT=$T/DejaVuSans.ttf WGPU_ADAPTER_NAME=nvidia
FIXTURES=damaged_helmet_64 BIN=$T PYTHON=python3 VARIANT=cuda_ad_rgb timeout ${1:-300} \
  bash tools/convergence_fixtures.sh $O ${2:-8192} -- --require-adapter nvidia > $O/run.md 2> $O/run.err
echo "rc=$? $(( $(date +%s) - S )) s"
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt; grep "==" $O/run.err; grep -i "error\|panic\|traceback" $O/run.err | grep -v "global logger" | head -5
sed -n '/^| scene |/,$p' $O/convergence.md
