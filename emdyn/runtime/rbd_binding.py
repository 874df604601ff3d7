"""ctypes access to the C rigid-body kernel (rbd.h) for tests and benchmarks.

:func:`build_library` compiles ``rbd.c`` (plus optional extra sources, e.g. the timing
harness of tests/c/rbd_harness.c) into a shared library; :class:`RbdKernel` holds one
model's tables in C layout and calls the kernel with numpy arrays. The generated model
code does not use this module: it links rbd.c with tables from
:func:`emdyn.codegen.rbd_tables.to_c`.
"""

from __future__ import annotations

import ctypes as C
import subprocess
from pathlib import Path

import numpy as np

from emdyn.runtime.headers import runtime_declarations

RUNTIME = Path(__file__).resolve().parent
#: Flags of the test/benchmark build: -O2, the least rbd.h asks for (the runtime library
#: itself is built at -O3, emdyn/codegen/build.py), plus warnings as errors so that the
#: kernel stays clean C99.
BUILD_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror", "-pedantic")

_dp = C.POINTER(C.c_double)
_ip = C.POINTER(C.c_int)


#: ``rbd_model`` as rbd.h declares it (its pointers set from raw addresses).
RbdModel = runtime_declarations().ctypes_struct("rbd_model")


_PROTOTYPES = {
    "rbd_work_size": (C.c_size_t, [C.POINTER(RbdModel)]),
    "rbd_check": (C.c_int, [C.POINTER(RbdModel), C.c_int]),
    "rbd_id": (C.c_int, [C.POINTER(RbdModel), _dp, _dp, _dp, _dp, _dp, _dp]),
    "rbd_mass_matrix": (C.c_int, [C.POINTER(RbdModel), _dp, _dp, _dp, C.c_int, _dp]),
    "rbd_id_derivatives": (C.c_int, [C.POINTER(RbdModel), _dp, _dp, _dp, _dp, _dp, _dp, C.c_int, _dp,
                                     C.c_int, _dp, C.c_int, _dp]),
    "rbd_kinematics": (C.c_int, [C.POINTER(RbdModel), _dp, _dp, _dp, _dp]),
    "rbd_kinematics_jacobian": (C.c_int, [C.POINTER(RbdModel), _dp, _dp, _dp, C.c_int, _dp, C.c_int]),
    "rbd_poses": (C.c_int, [C.POINTER(RbdModel), _dp, _dp, _dp, _dp, _dp]),
    "rbd_markers": (C.c_int, [C.POINTER(RbdModel), _dp, _dp, _dp, _dp]),
    "rbd_energy": (C.c_int, [C.POINTER(RbdModel), _dp, _dp, _dp, _dp, _dp, _dp]),
}


def build_library(out: Path, extra_sources=(), flags=BUILD_FLAGS, compiler: str = "cc") -> C.CDLL:
    """Compile rbd.c (+ ``extra_sources``) into the shared library ``out`` and load it."""
    cmd = [compiler, *flags, f"-I{RUNTIME}", str(RUNTIME / "rbd.c"), *map(str, extra_sources), "-lm",
           "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the rigid-body kernel failed:\n{' '.join(cmd)}\n{proc.stderr}")
    lib = C.CDLL(str(out))
    for fn, (res, args) in _PROTOTYPES.items():
        getattr(lib, fn).restype = res
        getattr(lib, fn).argtypes = args
    return lib


def _d(a):
    return a.ctypes.data_as(_dp)


class RbdKernel:
    """One model's tables in C layout, and numpy wrappers of the kernel's functions."""

    def __init__(self, lib: C.CDLL, tables: dict):
        self.lib, self.tables = lib, tables
        # C-contiguous copies owned here, so the struct's pointers stay valid
        self._keep = {k: np.ascontiguousarray(tables[k], dtype=np.int32 if k in (
            "parent", "type", "q_index", "v_index", "p_index", "p_gravity", "marker_link") else float)
            for k in ("parent", "type", "q_index", "v_index", "p_index", "p_gravity", "marker_link",
                      "axis", "R_pj", "R_cj", "q_lock", "marker_pos")}
        for k in ("marker_link", "marker_pos"):  # never hand C a NULL from an empty array
            if self._keep[k].size == 0:
                self._keep[k] = np.zeros(1, dtype=self._keep[k].dtype)
        self.model = RbdModel(n_links=tables["n_links"], nq=tables["nq"], nv=tables["nv"],
                              n_markers=tables["n_markers"], **{k: a.ctypes.data for k, a in self._keep.items()})
        self.ref = C.byref(self.model)
        if lib.rbd_check(self.ref, int(tables["np"])) != 0:
            raise ValueError("rbd_check rejected the tables")
        self.work = np.zeros(lib.rbd_work_size(self.ref))
        self.nq, self.nv = int(tables["nq"]), int(tables["nv"])

    @staticmethod
    def _arr(x, n):
        a = np.ascontiguousarray(x, dtype=float)
        return a if a.size else np.zeros(max(n, 1))

    def inverse_dynamics(self, p, q, v, a):
        tau = np.zeros(max(self.nv, 1))
        p, q, v, a = (self._arr(x, 1) for x in (p, q, v, a))
        self.lib.rbd_id(self.ref, _d(p), _d(q), _d(v), _d(a), _d(tau), _d(self.work))
        return tau[:self.nv]

    def mass_matrix(self, p, q):
        M = np.zeros((max(self.nv, 1), max(self.nv, 1)), order="F")
        p, q = self._arr(p, 1), self._arr(q, 1)
        self.lib.rbd_mass_matrix(self.ref, _d(p), _d(q), _d(M), max(self.nv, 1), _d(self.work))
        return M[:self.nv, :self.nv]

    def derivatives(self, p, q, v, a):
        """(tau, dtau/dq, dtau/dv, M) from one call of rbd_id_derivatives."""
        nq, nv = max(self.nq, 1), max(self.nv, 1)
        tau, dq = np.zeros(nv), np.zeros((nv, nq), order="F")
        dv, M = np.zeros((nv, nv), order="F"), np.zeros((nv, nv), order="F")
        p, q, v, a = (self._arr(x, 1) for x in (p, q, v, a))
        self.lib.rbd_id_derivatives(self.ref, _d(p), _d(q), _d(v), _d(a), _d(tau), _d(dq), nv, _d(dv), nv,
                                    _d(M), nv, _d(self.work))
        return tau[:self.nv], dq[:self.nv, :self.nq], dv[:self.nv, :self.nv], M[:self.nv, :self.nv]

    def kinematics(self, q, v, qd):
        res = np.zeros(max(self.nq, 1))
        q, v, qd = (self._arr(x, 1) for x in (q, v, qd))
        self.lib.rbd_kinematics(self.ref, _d(q), _d(v), _d(qd), _d(res))
        return res[:self.nq]

    def kinematics_jacobian(self, q, v):
        nq, nv = max(self.nq, 1), max(self.nv, 1)
        dq, dv = np.zeros((nq, nq), order="F"), np.zeros((nq, nv), order="F")
        q, v = self._arr(q, 1), self._arr(v, 1)
        self.lib.rbd_kinematics_jacobian(self.ref, _d(q), _d(v), _d(dq), nq, _d(dv), nq)
        return dq[:self.nq, :self.nq], dv[:self.nq, :self.nv]

    def poses(self, p, q):
        n = int(self.tables["n_links"])
        R, pos = np.zeros(9 * max(n, 1)), np.zeros(3 * max(n, 1))
        p, q = self._arr(p, 1), self._arr(q, 1)
        self.lib.rbd_poses(self.ref, _d(p), _d(q), _d(R), _d(pos), _d(self.work))
        return R[:9 * n].reshape(n, 3, 3), pos[:3 * n].reshape(n, 3)

    def markers(self, p, q):
        k = int(self.tables["n_markers"])
        xyz = np.zeros(3 * max(k, 1))
        p, q = self._arr(p, 1), self._arr(q, 1)
        self.lib.rbd_markers(self.ref, _d(p), _d(q), _d(xyz), _d(self.work))
        return xyz[:3 * k].reshape(k, 3)

    def energy(self, p, q, v):
        ke, pe = C.c_double(), C.c_double()
        p, q, v = (self._arr(x, 1) for x in (p, q, v))
        self.lib.rbd_energy(self.ref, _d(p), _d(q), _d(v), C.byref(ke), C.byref(pe), _d(self.work))
        return ke.value, pe.value
