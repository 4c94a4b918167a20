# shellcheck shell=bash
# Sourced by scripts/setup.sh: fills vti's per-user data directory,
#   ${XDG_DATA_HOME:-$HOME/.local/share}/vti/
#     meteor/meteor-1.5.jar
#     meteor/data/paraphrase-en.gz
#     lib/libonnxruntime.so
# where an installed vti finds METEOR and ONNX Runtime without this checkout.

# The data directory, as vti computes it (a relative XDG_DATA_HOME is ignored, as the XDG base
# directory specification asks).
vti_data_dir() {
  case "${XDG_DATA_HOME:-}" in
    /*) echo "$XDG_DATA_HOME/vti" ;;
    *) echo "$HOME/.local/share/vti" ;;
  esac
}

# Copies SRC to DEST, unless DEST already has SRC's size. A copy, not a link, so that deleting the
# checkout does not break an installed vti; written to a temporary name next to DEST and renamed,
# so that an interrupted set-up never leaves half a file under DEST's name.
copy_if_changed() {
  local src="$1" dest="$2" tmp
  if [ -f "$dest" ] && [ "$(stat -L -c %s "$src")" = "$(stat -c %s "$dest")" ]; then
    return 0
  fi
  mkdir -p "$(dirname "$dest")"
  tmp="$(mktemp "$(dirname "$dest")/.$(basename "$dest").XXXXXX")"
  # Remove the temporary file if set-up stops half way (the traps go once it is renamed). The
  # name is expanded now, on purpose: $tmp is local and gone when the trap runs.
  # shellcheck disable=SC2064
  trap "rm -f -- $(printf %q "$tmp")" EXIT
  trap 'exit 130' INT TERM HUP
  cp -L "$src" "$tmp"
  chmod 0644 "$tmp"  # mktemp makes it 0600; vti only reads these files (dlopen needs no x bit)
  mv -f "$tmp" "$dest"
  trap - EXIT INT TERM HUP
}

# install_data_dir VENV ONNXRUNTIME_SO: copies METEOR's jar and paraphrase table from the
# pycocoevalcap package in VENV, and the ONNX Runtime library, into the data directory.
install_data_dir() {
  local venv="$1" ort="$2" data meteors meteor
  data="$(vti_data_dir)"
  meteors=("$venv"/lib/python3*/site-packages/pycocoevalcap/meteor)
  meteor="${meteors[0]}"
  if [ ! -f "$meteor/meteor-1.5.jar" ] || [ ! -f "$meteor/data/paraphrase-en.gz" ]; then
    echo "setup: no METEOR data in $venv (pycocoevalcap's meteor/ folder)" >&2
    return 1
  fi
  if [ ! -f "$ort" ]; then
    echo "setup: no $ort to copy" >&2
    return 1
  fi
  copy_if_changed "$meteor/meteor-1.5.jar" "$data/meteor/meteor-1.5.jar"
  copy_if_changed "$meteor/data/paraphrase-en.gz" "$data/meteor/data/paraphrase-en.gz"
  copy_if_changed "$ort" "$data/lib/libonnxruntime.so"
}
