# shellcheck shell=bash
# Sourced, from the repository root, by the scripts that build or run vti (callers use set -e).
# Installs nothing: it puts cargo on PATH and checks that scripts/setup.sh has been run, so that
# a benchmark or parity run never starts apt-get or pip behind the user's back.
if [ -x "$HOME/.cargo/bin/cargo" ]; then export PATH="$HOME/.cargo/bin:$PATH"; fi
if [ ! -x .deps/venv/bin/python ] || [ ! -e .deps/lib/libonnxruntime.so ]; then
  echo "${0##*/}: run scripts/setup.sh first" >&2
  exit 1
fi
