#!/bin/bash
# Speed against error on every fixture scene but the DamagedHelmet on the H100: Mitsuba
# cuda_ad_rgb, then ours (tools/convergence_fixtures.sh), one call. Run from the repository root
# with this folder carried as .bench_c: convergence.xz (the stripped example), mitsuba.tar.xz
# (the mitsuba 3.9.1 and drjit 1.5.0 wheels without llvm, mono and spectral variants or stubs),
# scenes.tar (the shared scenes the fixtures read), DejaVuSans.ttf (the plot's font).
set -u
S=$(date +%s)
for f in .gl/*.deb; do dpkg -x $f /; done; ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json XDG_RUNTIME_DIR=/tmp
export __EGL_VENDOR_LIBRARY_FILENAMES=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
T=/tmp/pt; mkdir -p $T; C=.bench_c
xz -T4 -dc $C/convergence.xz > $T/convergence &
M=$(mktemp -d); tar -xJf $C/mitsuba.tar.xz -C $M &
mkdir -p ../shared/scenes && tar -xf $C/scenes.tar -C ../shared/scenes &
wait; chmod +x $T/*
O=/tmp/conv; mkdir -p $O
{ nvidia-smi --query-gpu=name,driver_version --format=csv; nproc; date -u; python3 --version; echo "binaries of ${BINARY_COMMIT:-unknown}"; } > $O/machine.txt 2>&1
export PYTHONPATH=$M CONVERGENCE_FONT=$PWD/$C/DejaVuSans.ttf WGPU_ADAPTER_NAME=nvidia
FIXTURES='cornell_box_64 measured_cornell_box_64 glass_64 veach_mis_96x64 veach_mis_sphere_lights_96x64 env_probe_64 sun_probe_64 flight_helmet_64' \
  BIN=$T PYTHON=python3 VARIANT=cuda_ad_rgb timeout ${1:-520} bash tools/convergence_fixtures.sh $O ${2:-8192} -- --require-adapter nvidia > $O/run.md 2> $O/run.err
echo "rc=$? $(( $(date +%s) - S )) s"
# The same scenes as one progressive render each (the clock sums the levels so far).
mkdir -p $O/progressive
F=; for f in cornell_box_64 measured_cornell_box_64 glass_64 veach_mis_96x64 veach_mis_sphere_lights_96x64 env_probe_64 sun_probe_64 flight_helmet_64; do F="$F --fixture tests/fixtures/reference/$f.exr"; done
timeout 120 $T/convergence $F --max-spp ${2:-8192} --require-adapter nvidia --mitsuba-dir $O --out-dir $O/progressive > $O/progressive/convergence.md 2> $O/progressive/run.err
echo "progressive rc=$? $(( $(date +%s) - S )) s"
(cd $O && tar czf $OUT/results.tgz .)
cat $O/machine.txt; grep "==" $O/run.err; grep -i "error\|panic\|traceback" $O/run.err | head -5
sed -n '/^| scene |/,$p' $O/convergence.md $O/progressive/convergence.md
