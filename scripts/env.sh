# Sourced by the scripts that build or run vti: sets the machine up (scripts/setup.sh), then puts
# cargo on PATH and points vti at the METEOR data that set-up installed.
bash scripts/setup.sh
if [ -x "$HOME/.cargo/bin/cargo" ]; then export PATH="$HOME/.cargo/bin:$PATH"; fi
VTI_METEOR_DATA="$(ls -d "$PWD"/.deps/venv/lib/python3*/site-packages/pycocoevalcap/meteor | head -1)"
export VTI_METEOR_DATA
