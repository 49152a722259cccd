"""Drives one instrument of a Fissure package live and prints the forces (as drive_spatula.c).

    python3 drive_spatula.py PACKAGE.fsp [STEPS] [OFFSET_MM]

Each step instrument 0 is set to the package's scripted pose at the end of the step, pushed
OFFSET_MM further along the blade's thickness axis; with offset 0 the forces equal those of
`fissure run PACKAGE.fsp`. Prints step,time_s,instrument,fx_n,fy_n,fz_n,contact_nodes,removed_total.
"""

import sys

from fissure_ctypes import Scene


def rotate(q, v):
    w, x, y, z = q
    t = (2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0]))
    return (v[0] + w * t[0] + (y * t[2] - z * t[1]),
            v[1] + w * t[1] + (z * t[0] - x * t[2]),
            v[2] + w * t[2] + (x * t[1] - y * t[0]))


def main():
    path = sys.argv[1]
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 100
    offset_m = float(sys.argv[3]) * 1e-3 if len(sys.argv) > 3 else 0.0
    with Scene(path) as scene:
        names = [scene.instrument_name(i) for i in range(scene.info.num_instruments)]
        print("step,time_s,instrument,fx_n,fy_n,fz_n,contact_nodes,removed_total")
        for _ in range(steps):
            pose = scene.scripted_pose(0, scene.info.time_s + scene.info.dt_s)
            if offset_m:
                axis = rotate(pose.orientation_wxyz, (0.0, 0.0, 1.0))
                for k in range(3):
                    pose.position_m[k] += offset_m * axis[k]
            scene.set_instrument_pose(0, pose)
            r = scene.step()
            for i, name in enumerate(names):
                f, _ = scene.instrument_wrench(i)
                print(f"{r.step},{r.time_s!r},{name},{f[0]!r},{f[1]!r},{f[2]!r},{r.contact_nodes},{r.removed_total}")
        tris, region = scene.boundary()
        print(f"boundary: {len(region)} triangles, regions {sorted(set(region))}", file=sys.stderr)


if __name__ == "__main__":
    main()
