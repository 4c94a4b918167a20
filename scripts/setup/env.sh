# shellcheck shell=bash
# Sourced, from the repository root, by the scripts that build or run vti (callers use set -e).
# Installs nothing: it puts cargo on PATH and checks that scripts/setup.sh has been run, so that
# a benchmark or parity run never starts apt-get or pip behind the user's back.
if [ -x "$HOME/.cargo/bin/cargo" ]; then export PATH="$HOME/.cargo/bin:$PATH"; fi
if [ ! -x .deps/venv/bin/python ] || [ ! -e .deps/lib/libonnxruntime.so ]; then
  echo "${0##*/}: run scripts/setup.sh first" >&2
  exit 1
fi
# A CUDA toolkit from `scripts/setup.sh --cuda`: nvcc and the headers for `--features cuda`,
# H100/H200 code unless CUDA_COMPUTE_CAP says otherwise. Its stubs stand in for the driver and
# the CUDA libraries only where this machine has no driver (a CPU-only build or test machine):
# on a GPU machine the real ones must win, or CUDA would see no device.
if [ -x .deps/cuda/bin/nvcc ]; then
  export CUDA_ROOT="$PWD/.deps/cuda"
  export PATH="$CUDA_ROOT/bin:$PATH"
  export CUDA_COMPUTE_CAP="${CUDA_COMPUTE_CAP:-90}"
  # (The list is searched whole: `| grep -q` under pipefail can fail on a machine that has it.)
  case "$(/sbin/ldconfig -p 2>/dev/null)" in
    *"libcuda.so.1 "*) ;;
    *) export LD_LIBRARY_PATH="$CUDA_ROOT/lib/stubs:$CUDA_ROOT/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;;
  esac
fi
