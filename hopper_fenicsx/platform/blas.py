"""Which BLAS this process's PETSc and MUMPS run on, and its thread count.

Debian's PETSc links the reference BLAS's soname, libblas.so.3; the alternatives system
points it at the reference BLAS or at OpenBLAS (`libopenblas0-pthread`, which the
Makefile installs), and OpenBLAS makes MUMPS's factorisations 2.5-4x faster at 2e5 dofs
and above. What is loaded is read off the process's own memory map, so it is what runs.
"""
from __future__ import annotations

import ctypes
import re
from pathlib import Path


def _loaded_libraries() -> list[str]:
    try:
        lines = Path("/proc/self/maps").read_text().splitlines()
    except OSError:
        return []
    return sorted({line.split()[-1] for line in lines if re.search(r"\.so[.\d]*$", line)})


def _openblas(libraries: list[str]):
    for path in libraries:
        if "openblas" in Path(path).name:
            try:
                return ctypes.CDLL(path)
            except OSError:
                return None
    return None


def in_use() -> dict:
    """{"blas": the BLAS library file PETSc resolves, "kind": "OpenBLAS ..." or
    "reference" or "unknown", "threads": OpenBLAS's thread count (None otherwise)}."""
    libraries = _loaded_libraries()
    blas = next((p for p in libraries if re.search(r"/lib(open)?blas[^/]*\.so", p)), None)
    kind, threads = "unknown", None
    library = _openblas(libraries)
    if library is not None:
        config = getattr(library, "openblas_get_config", None)
        if config is not None:
            config.restype = ctypes.c_char_p
            kind = config().decode(errors="replace").strip()  # "OpenBLAS 0.3.21 ..."
        else:
            kind = "OpenBLAS"
        get_threads = getattr(library, "openblas_get_num_threads", None)
        threads = int(get_threads()) if get_threads is not None else None
    elif blas is not None and "/blas/" in blas:
        kind = "reference"
    return {"blas": blas, "kind": kind, "threads": threads}


def set_threads(count: int) -> bool:
    """Set OpenBLAS's thread count in this process (after it was loaded); False if the
    BLAS is not OpenBLAS."""
    library = _openblas(_loaded_libraries())
    setter = getattr(library, "openblas_set_num_threads", None) if library else None
    if setter is None:
        return False
    setter(int(count))
    return True
