#!/bin/bash
# Speed against error on the DamagedHelmet on the H100, the one fixture that did not fit beside
# the others: Mitsuba cuda_ad_rgb, then ours, one call. Run from the repository root with this
# folder's files carried as .bench_d: convergence.xz (the stripped example), mitsuba.tar.xz (the
# mitsuba 3.9.1 and drjit 1.5.0 wheels as for run.sh, with the plugins listed in README.md
# removed as well), dh.glb.xz (the exported copy the reference was rendered from:
# `export --gltf ../shared/scenes/damaged-helmet/DamagedHelmet.glb --size 64x64 --out /tmp/dh.glb`),
# DejaVuSans.ttf (the plot's font).
set -u
S=$(date +%s)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
export __EGL_VENDOR_LIBRARY_FILENAMES=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
T=/tmp/pt; mkdir -p $T; C=.bench_d
xz -T4 -dc $C/convergence.xz > $T/convergence &
xz -T4 -dc $C/dh.glb.xz > /tmp/dh.glb &
M=$(mktemp -d); tar -xJf $C/mitsuba.tar.xz -C $M &
wait; chmod +x $T/*
O=/tmp/conv; mkdir -p $O
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; python3 --version; echo "binaries of ${BINARY_COMMIT:-unknown}"; } > $O/machine.txt 2>&1
export PYTHONPATH=$M CONVERGENCE_FONT=$PWD/$C/DejaVuSans.ttf WGPU_ADAPTER_NAME=nvidia
FIXTURES=damaged_helmet_64 BIN=$T PYTHON=python3 VARIANT=cuda_ad_rgb timeout ${1:-300} \
  bash tools/convergence_fixtures.sh $O ${2:-8192} -- --require-adapter nvidia > $O/run.md 2> $O/run.err
echo "rc=$? $(( $(date +%s) - S )) s"
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt; grep "==" $O/run.err; grep -i "error\|panic\|traceback" $O/run.err | grep -v "global logger" | head -5
sed -n '/^| scene |/,$p' $O/convergence.md
