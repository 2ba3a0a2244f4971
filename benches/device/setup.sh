# Sourced by the device scripts (run.sh, realtime.sh) with the kit folder as $1: installs the
# Vulkan loader from .gl/, points it at the NVIDIA driver, unpacks the kit's .xz binaries into
# $B and writes the machine's description to $O/machine.txt. Defines `stage` for progress lines.
kit=$1
for f in .gl/*.deb; do dpkg -x "$f" /; done
ldconfig 2>/dev/null
if [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
  export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
  export __EGL_VENDOR_LIBRARY_FILENAMES=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
fi
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
O=${OUT:-out/device}
mkdir -p "$O"
B=$(mktemp -d)
for f in "$kit"/*.xz; do
  n=$(basename "$f" .xz)
  xz -dc "$f" > "$B/$n" && chmod +x "$B/$n"
done
{ nvidia-smi --query-gpu=name,driver_version,clocks.max.sm --format=csv; nproc; date -u; } > "$O/machine.txt" 2>&1
stage() { echo "== $1 $(date -u +%T)" >&2; }
