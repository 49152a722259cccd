"""The Fissure runtime from Python through ctypes (capi/include/fissure.h, no build step).

    from fissure_ctypes import Scene
    with Scene("blunt-dissection.fsp") as scene:
        report = scene.step()
        force, torque = scene.instrument_wrench(0)

The library is found at $FISSURE_LIB, else as target/release/libfissure_capi.so (.dylib, .dll)
beside this checkout. Every call checks the status and raises FissureError with the library's
message.
"""

import ctypes as C
import os
import sys
from pathlib import Path


class Pose(C.Structure):
    _fields_ = [("position_m", C.c_double * 3), ("orientation_wxyz", C.c_double * 4)]


class Wrench(C.Structure):
    _fields_ = [("force_n", C.c_double * 3), ("torque_n_m", C.c_double * 3)]


class Blade(C.Structure):
    _fields_ = [(n, C.c_double) for n in ("length_m", "width_m", "thickness_m", "edge_radius_m")]


class SceneInfo(C.Structure):
    _fields_ = [("num_nodes", C.c_uint64), ("num_tets", C.c_uint64), ("num_instruments", C.c_uint64),
                ("num_groups", C.c_uint64), ("has_fracture", C.c_uint32), ("backend", C.c_uint32),
                ("dt_s", C.c_double), ("time_s", C.c_double)]


class StepReport(C.Structure):
    _fields_ = [("step", C.c_uint64), ("time_s", C.c_double), ("step_ms", C.c_double),
                ("cg_iterations", C.c_uint64), ("rel_residual", C.c_double), ("converged", C.c_uint32),
                ("inverted_elements", C.c_uint32), ("max_displacement_m", C.c_double),
                ("contact_nodes", C.c_uint64), ("captured", C.c_uint64), ("released", C.c_uint64),
                ("removed_elements", C.c_uint64), ("removed_total", C.c_uint64),
                ("boundary_changed", C.c_uint32), ("reserved", C.c_uint32)]


class FissureError(RuntimeError):
    pass


def _library_path():
    if os.environ.get("FISSURE_LIB"):
        return os.environ["FISSURE_LIB"]
    name = {"win32": "fissure_capi.dll", "darwin": "libfissure_capi.dylib"}.get(sys.platform, "libfissure_capi.so")
    return str(Path(__file__).resolve().parents[3] / "target" / "release" / name)


_lib = C.CDLL(_library_path())
_P = C.POINTER
_signatures = {
    "fissure_version": ([], C.c_char_p),
    "fissure_last_error": ([], C.c_char_p),
    "fissure_open": ([C.c_char_p, C.c_uint32, _P(C.c_void_p)], C.c_int),
    "fissure_free": ([C.c_void_p], None),
    "fissure_info": ([C.c_void_p, _P(SceneInfo)], C.c_int),
    "fissure_instrument_name": ([C.c_void_p, C.c_uint64, _P(C.c_char_p)], C.c_int),
    "fissure_instrument_index": ([C.c_void_p, C.c_char_p, _P(C.c_uint64)], C.c_int),
    "fissure_instrument_blade": ([C.c_void_p, C.c_uint64, _P(Blade)], C.c_int),
    "fissure_instrument_pose": ([C.c_void_p, C.c_uint64, _P(Pose)], C.c_int),
    "fissure_scripted_pose": ([C.c_void_p, C.c_uint64, C.c_double, _P(Pose)], C.c_int),
    "fissure_set_instrument_pose": ([C.c_void_p, C.c_uint64, _P(Pose)], C.c_int),
    "fissure_step": ([C.c_void_p, _P(StepReport)], C.c_int),
    "fissure_instrument_wrench": ([C.c_void_p, C.c_uint64, _P(Wrench)], C.c_int),
    "fissure_positions": ([C.c_void_p, _P(_P(C.c_double)), _P(C.c_uint64)], C.c_int),
    "fissure_boundary": ([C.c_void_p, _P(_P(C.c_uint32)), _P(_P(C.c_uint32)), _P(C.c_uint64), _P(C.c_uint64)], C.c_int),
    "fissure_removed_elements": ([C.c_void_p, _P(_P(C.c_uint32)), _P(C.c_uint64)], C.c_int),
}
for _name, (_args, _ret) in _signatures.items():
    _f = getattr(_lib, _name)
    _f.argtypes, _f.restype = _args, _ret


def _check(status, what):
    if status != 0:
        raise FissureError(f"{what} ({status}): {_lib.fissure_last_error().decode()}")


class Scene:
    """An open scene: a package (.fsp), a scenario source (.toml) or a built-in scene's name."""

    def __init__(self, path, backend=0):
        self._h = C.c_void_p()
        _check(_lib.fissure_open(str(path).encode(), backend, C.byref(self._h)), "fissure_open")
        self.info = SceneInfo()
        _check(_lib.fissure_info(self._h, C.byref(self.info)), "fissure_info")

    def close(self):
        if self._h:
            _lib.fissure_free(self._h)
            self._h = C.c_void_p()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def instrument_name(self, i):
        name = C.c_char_p()
        _check(_lib.fissure_instrument_name(self._h, i, C.byref(name)), "fissure_instrument_name")
        return name.value.decode()

    def scripted_pose(self, i, t_s):
        pose = Pose()
        _check(_lib.fissure_scripted_pose(self._h, i, t_s, C.byref(pose)), "fissure_scripted_pose")
        return pose

    def set_instrument_pose(self, i, pose):
        _check(_lib.fissure_set_instrument_pose(self._h, i, C.byref(pose)), "fissure_set_instrument_pose")

    def step(self):
        report = StepReport()
        _check(_lib.fissure_step(self._h, C.byref(report)), "fissure_step")
        self.info.time_s = report.time_s
        return report

    def instrument_wrench(self, i):
        w = Wrench()
        _check(_lib.fissure_instrument_wrench(self._h, i, C.byref(w)), "fissure_instrument_wrench")
        return tuple(w.force_n), tuple(w.torque_n_m)

    def positions(self):
        """A copy of the node positions, a flat list of 3 x nodes floats (metres)."""
        ptr, n = _P(C.c_double)(), C.c_uint64()
        _check(_lib.fissure_positions(self._h, C.byref(ptr), C.byref(n)), "fissure_positions")
        return ptr[: n.value]

    def boundary(self):
        """The boundary triangles now: (flat node indices, region id per triangle)."""
        tris, region, n, version = _P(C.c_uint32)(), _P(C.c_uint32)(), C.c_uint64(), C.c_uint64()
        _check(_lib.fissure_boundary(self._h, C.byref(tris), C.byref(region), C.byref(n), C.byref(version)),
               "fissure_boundary")
        return tris[: 3 * n.value], region[: n.value]


def version():
    return _lib.fissure_version().decode()
