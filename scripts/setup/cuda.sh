# shellcheck shell=bash
# Sourced by scripts/setup.sh --cuda: installs CUDA 13.0's compiler, headers and runtime into
# .deps/cuda from NVIDIA's PyPI wheels (no apt, no GPU), and link-time stubs of the driver and of
# cuBLAS, cuBLASLt, cuRAND and NVRTC (scripts/setup/cuda_stubs.py says why stubs).
#
# 13.0, not newer: cudarc 0.19 (candle 0.11's CUDA layer) knows toolkits up to 13.4, and GPU nodes
# with driver 580 run CUDA 13.0, where code built by a newer toolkit may not load.
cuda_wheels=(nvidia-cuda-nvcc==13.0.88 nvidia-nvvm==13.0.88 nvidia-cuda-crt==13.0.88
  nvidia-cuda-runtime==13.0.96 nvidia-cuda-cccl==13.0.85)

# install_cuda ROOT: fills ROOT/.deps/cuda (bin/nvcc, nvvm/, include/, lib/, lib/stubs/).
install_cuda() {
  local root="$1" dest="$1/.deps/cuda" tmp cudarc
  if [ -x "$dest/bin/nvcc" ] && [ -e "$dest/lib/stubs/libcuda.so.1" ]; then
    return 0
  fi
  echo "setup: installing CUDA 13.0 (nvcc, headers, runtime) from PyPI wheels into .deps/cuda" >&2
  tmp="$(mktemp -d "$root/.deps/.cuda.XXXXXX")"
  # shellcheck disable=SC2064
  trap "rm -rf -- $(printf %q "$tmp")" EXIT
  # The project venv's pip: Debian's python3 comes without one.
  "$root/.deps/venv/bin/pip" download --quiet --disable-pip-version-check --no-deps -d "$tmp/wheels" \
    "${cuda_wheels[@]}" >&2
  for w in "$tmp"/wheels/*.whl; do
    python3 -m zipfile -e "$w" "$tmp/unpacked"
  done
  mv "$tmp/unpacked/nvidia/cu13" "$tmp/cuda"
  chmod +x "$tmp"/cuda/bin/* "$tmp"/cuda/nvvm/bin/*
  ln -sf libcudart.so.13 "$tmp/cuda/lib/libcudart.so"
  # The stubs are made from cudarc's bindings, so its source must be on this machine.
  (cd "$root" && cargo fetch --locked --quiet)
  cudarc="$(ls -d "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/cudarc-"$(cudarc_version "$root")" | head -1)"
  python3 "$root/scripts/setup/cuda_stubs.py" "$tmp/cuda/include/cuda.h" "$cudarc" "$tmp/cuda/lib/stubs"
  rm -rf "$dest"
  mv "$tmp/cuda" "$dest"
  rm -rf "$tmp"
  trap - EXIT
}

# The cudarc version in Cargo.lock.
cudarc_version() {
  sed -n '/^name = "cudarc"$/{n;s/^version = "\(.*\)"$/\1/p;}' "$1/Cargo.lock"
}
