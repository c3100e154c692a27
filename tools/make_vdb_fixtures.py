"""Writes the OpenVDB files tests/test_volumes.py reads (tests/data/vdb/), with OpenVDB's own
Python module: run it with a Python that imports pyopenvdb (Debian: apt install
python3-openvdb; then /usr/bin/python3 tools/make_vdb_fixtures.py). The files are small and
committed, so that the readers are tested where OpenVDB is not installed.

- fog_box.vdb: a fog volume ``density`` of 8 x 4 x 2 voxels of 1.0 from index (3, -2, 5),
  voxel size 0.5, and a vec3 grid ``Cd`` (0.9, 0.2, 0.1) on the same voxels
- fog_ball.vdb: a fog volume ``smoke`` of a ball of radius 6 voxels, values 2.5 inside
- level_set.vdb: a level-set sphere ``surface`` of radius 5 voxels (voxel size 0.1), band 3
- sheared.vdb, stretched.vdb: a fog ``density`` under a sheared / a non-uniform scale transform
- empty.vdb: a float grid ``density`` with no active voxel
- vectors_only.vdb: a single vec3 grid ``velocity``
"""

import sys
from pathlib import Path

import numpy as np
import pyopenvdb as vdb

out = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent / "tests" / "data" / "vdb")
out.mkdir(parents=True, exist_ok=True)


def fog(name, values, ijk, matrix):
    g = vdb.FloatGrid()
    g.name = name
    g.gridClass = vdb.GridClass.FOG_VOLUME
    g.transform = vdb.createLinearTransform(matrix)
    g.copyFromArray(np.asarray(values, np.float32), ijk=ijk, tolerance=0.0)
    return g


def scale(s, t=(0.0, 0.0, 0.0)):
    return [[s, 0, 0, 0], [0, s, 0, 0], [0, 0, s, 0], [*t, 1]]


box = fog("density", np.ones((8, 4, 2)), (3, -2, 5), scale(0.5, (1.0, 2.0, 3.0)))
cd = vdb.Vec3SGrid()
cd.name = "Cd"
cd.transform = box.transform
cd.copyFromArray(np.broadcast_to(np.float32([0.9, 0.2, 0.1]), (8, 4, 2, 3)).copy(), ijk=(3, -2, 5),
                 tolerance=(0.0, 0.0, 0.0))
vdb.write(str(out / "fog_box.vdb"), grids=[box, cd])

i = np.arange(16) - 7.5
r = np.sqrt(i[:, None, None] ** 2 + i[None, :, None] ** 2 + i[None, None, :] ** 2)
vdb.write(str(out / "fog_ball.vdb"), grids=[fog("smoke", np.where(r < 6, 2.5, 0.0), (0, 0, 0), scale(0.2))])

ls = vdb.createLevelSetSphere(radius=0.5, center=(0.0, 0.0, 0.0), voxelSize=0.1, halfWidth=3.0)
ls.name = "surface"
vdb.write(str(out / "level_set.vdb"), grids=[ls])

vdb.write(str(out / "sheared.vdb"), grids=[fog("density", np.ones((2, 2, 2)), (0, 0, 0),
                                              [[1, 0, 0, 0], [0.5, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])])
vdb.write(str(out / "stretched.vdb"), grids=[fog("density", np.ones((2, 2, 2)), (0, 0, 0),
                                                [[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])])
empty = vdb.FloatGrid()
empty.name = "density"
vdb.write(str(out / "empty.vdb"), grids=[empty])
vel = vdb.Vec3SGrid()
vel.name = "velocity"
vel.copyFromArray(np.ones((2, 2, 2, 3), np.float32), ijk=(0, 0, 0), tolerance=(0.0, 0.0, 0.0))
vdb.write(str(out / "vectors_only.vdb"), grids=[vel])
print("wrote", ", ".join(sorted(p.name for p in out.glob("*.vdb"))), "to", out)
