"""Writes link-time stubs of the CUDA libraries that candle links against, into OUT_DIR.

Usage: python3 scripts/setup/cuda_stubs.py CUDA_H CUDARC_SRC OUT_DIR

A CUDA build of vti links against libcuda (the driver's), libcublas, libcublasLt, libcurand and
libnvrtc. Only the driver provides libcuda, and the others' wheels weigh half a gigabyte, of
which a build uses nothing but the names. A stub has each function the real library exports
under the real library's soname, each returning an error code; the binary then carries only
NEEDED entries for those sonames and, on a GPU node, the dynamic loader binds it to the node's
real driver and CUDA libraries (those of its PyTorch install, say). Nothing may run against a
stub except a CPU-only process: libcuda's cuInit answers "no device", which candle reports.

libcuda's names come from cuda.h, preprocessed as the driver's own build sees it (the versioned
`_v2` names and the older ones both); the others' from cudarc's bindings, which are exactly the
functions a build may reference.
"""

import os
import re
import subprocess
import sys
import tempfile

# (stub file, soname, cudarc's binding module, the error value a stub returns)
CUDARC_LIBS = [
    ("libcublas.so", "libcublas.so.13", "cublas", 1),  # CUBLAS_STATUS_NOT_INITIALIZED
    ("libcublasLt.so", "libcublasLt.so.13", "cublaslt", 1),
    ("libcurand.so", "libcurand.so.10", "curand", 203),  # CURAND_STATUS_INITIALIZATION_FAILED
    ("libnvrtc.so", "libnvrtc.so.13", "nvrtc", 7),  # NVRTC_ERROR_BUILTIN_OPERATION_FAILURE
]
CUDA_ERROR_NO_DEVICE = 100


def driver_names(cuda_h):
    include = os.path.dirname(cuda_h)
    text = subprocess.run(
        ["gcc", "-E", "-P", "-D__CUDA_API_VERSION_INTERNAL", "-I", include, cuda_h],
        check=True, capture_output=True, text=True,
    ).stdout
    return sorted(set(re.findall(r"\bCUresult\s+(cu\w+)\s*\(", text)))


def cudarc_names(cudarc_src, module):
    with open(os.path.join(cudarc_src, "src", module, "sys", "mod.rs")) as f:
        return sorted(set(re.findall(r"^pub unsafe fn (\w+)\(", f.read(), re.M)))


def build(out_dir, file_name, soname, names, value):
    if not names:
        sys.exit(f"cuda_stubs: no functions found for {soname}")
    source = "".join(f"int {n}(void) {{ return {value}; }}\n" for n in names)
    with tempfile.NamedTemporaryFile("w", suffix=".c", delete=False) as f:
        f.write(source)
    tmp = os.path.join(out_dir, f".{file_name}.tmp")
    try:
        subprocess.run(
            ["gcc", "-shared", "-fPIC", "-O0", f"-Wl,-soname,{soname}", "-o", tmp, f.name],
            check=True,
        )
    finally:
        os.unlink(f.name)
    os.replace(tmp, os.path.join(out_dir, file_name))
    # The soname's own name too, so that a CPU-only test run can load the stub by it.
    link = os.path.join(out_dir, soname)
    if os.path.lexists(link):
        os.unlink(link)
    os.symlink(file_name, link)
    print(f"cuda_stubs: {soname}: {len(names)} functions", file=sys.stderr)


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__.strip().splitlines()[2])
    cuda_h, cudarc_src, out_dir = sys.argv[1:]
    os.makedirs(out_dir, exist_ok=True)
    build(out_dir, "libcuda.so", "libcuda.so.1", driver_names(cuda_h), CUDA_ERROR_NO_DEVICE)
    for file_name, soname, module, value in CUDARC_LIBS:
        build(out_dir, file_name, soname, cudarc_names(cudarc_src, module), value)


if __name__ == "__main__":
    main()
