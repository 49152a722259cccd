"""Reads a Fissure package (.fsp) with numpy alone: no Rust, no library.

    python3 read_package.py PACKAGE.fsp

Checks the header, the manifest's and every array's CRC-32 (docs/package-format.md), loads each
array as a numpy array of its shape, and prints the array table as `fissure inspect` does, then
what the arrays hold. `load()` is the part to copy into an app.
"""

import json
import struct
import sys
import zlib

import numpy as np

MAGIC = b"FISSPKG\0"
NEWEST_SCHEMA = 5
DTYPES = {"f64": "<f8", "u32": "<u4"}


class PackageError(ValueError):
    pass


def load(path):
    """(manifest dict, {array name: numpy array}) of the package at `path`."""
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 24 or data[:8] != MAGIC:
        raise PackageError(f"{path}: not a Fissure package (no FISSPKG magic)")
    schema, crc, length = struct.unpack_from("<IIQ", data, 8)
    if not 1 <= schema <= NEWEST_SCHEMA:
        raise PackageError(f"{path}: schema {schema}, this reader knows 1 to {NEWEST_SCHEMA}")
    if 24 + length > len(data):
        raise PackageError(f"{path}: manifest of {length} bytes runs past the end (truncated?)")
    raw = data[24:24 + length]
    if schema >= 2 and zlib.crc32(raw) != crc:
        raise PackageError(f"{path}: manifest CRC-32 {zlib.crc32(raw):08x}, header says {crc:08x}")
    manifest = json.loads(raw.decode("utf-8"))
    arrays = {}
    for e in manifest["arrays"]:
        start, size = e["offset"], e["bytes"]
        if start % 8 or start + size > len(data):
            raise PackageError(f"{path}: array {e['name']}: bad offset {start} or size {size}")
        chunk = data[start:start + size]
        if zlib.crc32(chunk) != e["crc32"]:
            raise PackageError(f"{path}: array {e['name']}: CRC-32 {zlib.crc32(chunk):08x}, manifest says {e['crc32']:08x}")
        a = np.frombuffer(chunk, dtype=DTYPES[e["dtype"]])
        if a.size != int(np.prod(e["shape"], dtype=np.int64)):
            raise PackageError(f"{path}: array {e['name']}: {a.size} values for shape {e['shape']}")
        arrays[e["name"]] = a.reshape(e["shape"])
    return manifest, arrays


def main():
    path = sys.argv[1]
    m, a = load(path)
    print(f"{path}: schema {m['schema']}, scene '{m['name']}', {m['num_nodes']} nodes, {m['num_tets']} tets")
    print("  {:<20} {:>4} {:>14} {:>10} {:>10}".format("array", "type", "shape", "bytes", "crc32"))
    for e in m["arrays"]:
        shape = "[" + ", ".join(str(d) for d in e["shape"]) + "]"
        print("  {:<20} {:>4} {:>14} {:>10} {:>10}".format(e["name"], e["dtype"], shape, e["bytes"], f"{e['crc32']:08x}"))
    rest, tets = a["rest_m"], a["tets"]
    lo, hi = rest.min(axis=0) * 1e3, rest.max(axis=0) * 1e3
    print(f"bounding box {np.round(lo, 2).tolist()} to {np.round(hi, 2).tolist()} mm")
    print(f"mass {a['mass_kg'].sum():.6g} kg, volume {a['volume_m3'].sum():.6g} m^3, regions {np.unique(a['region']).tolist()}")
    if "boundary.triangles" in a:
        t = a["boundary.triangles"]
        p = rest[t]
        # Outward winding: the signed volume enclosed by the boundary is the mesh's volume.
        enclosed = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0
        print(f"boundary: {len(t)} triangles enclosing {enclosed:.6g} m^3")
    for g in m["groups"]:
        print(f"group '{g['group']['name']}': {len(a[g['nodes_array']])} nodes")
    for i in m["instruments"]:
        print(f"instrument '{i['name']}': {i['length_m']} x {i['width_m']} x {i['thickness_m']} m, motion {next(iter(i['motion']))}")


if __name__ == "__main__":
    try:
        main()
    except PackageError as e:
        sys.exit(f"error: {e}")
