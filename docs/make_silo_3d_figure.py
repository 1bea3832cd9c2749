"""docs/figures/silo-3d-roles.png: three 3-D silo meshes (round with a fully offset outlet,
pyramid with a half offset, flat-bottomed box with an orifice at the wall), the boundary
triangles of their back half (y > 0) coloured by role, seen from the front, so the
hopper's inside and the outlet show. /usr/bin/python3 docs/make_silo_3d_figure.py"""
import sys
import tempfile
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
from hopper_fenicsx.mesh.geometry_3d import write_msh_3d  # noqa: E402
from hopper_fenicsx.scene.geometry_3d import Silo3D  # noqa: E402
from test_geometry_3d import read_msh41  # noqa: E402  (the tests' reader of the .msh)

COLOURS = {"bin_wall": "#4c72b0", "hopper_wall": "#dd8452", "outlet": "#c44e52",
           "top": "#8fbc8f", "floor": "#8172b3"}
SILOS = {
    "round, outlet_offset = 0.4 (full)": Silo3D(outlet_offset=0.4, outlet_refinement=0.5),
    "pyramid 1 x 0.8, outlet 0.2 x 0.1,\noutlet_offset = 0.2 (half)": Silo3D(
        shape="rectangular", bin_depth=0.8, outlet_depth=0.1, outlet_offset=0.2),
    "flat box, orifice 0.2 x 0.2 at the wall\n(outlet_offset = 0.4)": Silo3D(
        shape="rectangular", hopper="flat", outlet_offset=0.4),
}


def draw(ax, silo, x, groups):
    """One collection for all roles, so that mplot3d sorts every triangle by depth."""
    light = np.array([-0.3, -0.8, 0.5]) / np.linalg.norm([-0.3, -0.8, 0.5])
    faces, colours = [], []
    for role in silo.roles:
        tri = groups[role]
        keep = x[tri][:, :, 1].mean(axis=1) > -1e-9  # the back half
        faces.append(x[tri[keep]])
        colours += [matplotlib.colors.to_rgb(COLOURS[role])] * int(keep.sum())
    faces = np.vstack(faces)
    normal = np.cross(faces[:, 1] - faces[:, 0], faces[:, 2] - faces[:, 0])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    shade = 0.55 + 0.45 * np.abs(normal @ light)
    ax.add_collection3d(Poly3DCollection(faces, facecolors=shade[:, None] * np.array(colours),
                                         edgecolors="k", linewidths=0.15))
    ax.set_xlim(-0.5, 0.5), ax.set_ylim(-0.5, 0.5), ax.set_zlim(0, silo.top_z)
    ax.set_box_aspect((1, 1, silo.top_z))
    ax.view_init(elev=28, azim=-75)
    ax.set_xlabel("x"), ax.set_ylabel("y"), ax.set_zlabel("z")


def main(out=ROOT / "docs" / "figures" / "silo-3d-roles.png"):
    fig = plt.figure(figsize=(12, 6.2))
    with tempfile.TemporaryDirectory() as folder:
        for k, (title, silo) in enumerate(SILOS.items()):
            x, groups = read_msh41(write_msh_3d(silo, Path(folder) / f"{k}.msh"))
            ax = fig.add_subplot(1, 3, k + 1, projection="3d")
            draw(ax, silo, x, groups)
            ax.set_title(f"{title}\n{len(groups['granular'])} tetrahedra", fontsize=9)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in COLOURS.values()]
    fig.legend(handles, list(COLOURS), loc="lower center", ncol=5, frameon=False)
    fig.suptitle("3-D silo meshes: the back half's boundary triangles by role (mesh_size 0.1 m)")
    fig.tight_layout(rect=(0, 0.05, 1, 0.95))
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main()
