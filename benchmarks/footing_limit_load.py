"""Does a quasi-static limit load converge as the mesh is refined, with non-associated flow?

A smooth rigid strip footing (half-width 0.5 m, symmetry on x = 0) pressed into a weightless
cohesive-frictional layer (c = 10 kPa, phi = 30 deg, E = 5e7 Pa, nu = 0.3), 12 m wide and
6 m deep, frictionless sides and bottom (Prandtl's mechanism reaches 4.8 m from the axis; a
7 m by 4 m layer cut it and lowered the load by 10%). With associated flow (psi = phi) the limit load is
Prandtl's q = c N_c, N_c = (exp(pi tan phi) tan^2(45 + phi/2) - 1) cot phi = 30.14; with
psi = 0 it is lower, and non-associated flow is known to give limit loads that depend on the
mesh. The footing moves down at 1 cm/s to t_end; the load q = F / 0.5 (F the footing's
normal reaction per metre of the half model) is read at every output time: the plateau's
last value and its spread over the plateau (t >= T_PLATEAU).

The meshes are graded by gmsh (a size h over the mechanism, x < 7 m and y > 2.5 m, three
times h outside), written to CACHE/meshes/ and read through `mesh.file`. The scene is data
(CACHE/scenes/footing-hH.toml, never replaced); the package code is not changed.

    PYTHONPATH=. OPENBLAS_NUM_THREADS=1 /usr/bin/python3 benchmarks/footing_limit_load.py \\
        --cache /tmp/footing_study [--sizes 0.1,0.07,0.05] [--psi 30,0]

Runs are cached under CACHE/runs/ (a finished run is not repeated); prints the table.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path

WIDTH, DEPTH, HALF = 12.0, 6.0, 0.5
C, PHI = 1.0e4, 30.0
T_END, DT, T_PLATEAU = 6.0, 0.2, 4.0
SCENE = f"""name = "strip_footing"
description = "A smooth rigid strip footing (half, symmetry on x = 0) on a weightless c-phi layer"

[mesh]
file = "MESH"

[material]
model = "mohr_coulomb"
E = 5.0e7
nu = 0.3
phi = {PHI}
psi = 0.0
c = {C}

[loading]
gravity = 0.0

[time]
dt = {DT}
t_end = {T_END}

[output]
xdmf = false
figures = false
times = [1.0, 2.0, 3.0, 4.0, 4.4, 4.8, 5.2, 5.6, 6.0]

[boundaries.bottom]
kind = "slip"

[boundaries.right]
kind = "slip"

[boundaries.surface]
kind = "traction"

[boundaries.footing]
kind = "slip"
normal_velocity = -1.0e-2  # m/s into the layer

[boundaries.left]
kind = "symmetry"
"""


def prandtl(phi_degrees: float) -> float:
    phi = math.radians(phi_degrees)
    n_q = math.exp(math.pi * math.tan(phi)) * math.tan(math.pi / 4 + phi / 2) ** 2
    return (n_q - 1) / math.tan(phi)


def make_mesh(path: Path, h: float) -> None:
    """The layer's graded triangle mesh with the five named boundaries."""
    import gmsh
    gmsh.initialize(["-noenv"])
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("footing")
    points = [(0, 0), (WIDTH, 0), (WIDTH, DEPTH), (HALF, DEPTH), (0, DEPTH)]
    tags = [gmsh.model.geo.addPoint(x, y, 0) for x, y in points]
    lines = [gmsh.model.geo.addLine(tags[i], tags[(i + 1) % 5]) for i in range(5)]
    loop = gmsh.model.geo.addCurveLoop(lines)
    surface = gmsh.model.geo.addPlaneSurface([loop])
    gmsh.model.geo.synchronize()
    for line, name in zip(lines, ("bottom", "right", "surface", "footing", "left")):
        gmsh.model.setPhysicalName(1, gmsh.model.addPhysicalGroup(1, [line]), name)
    gmsh.model.setPhysicalName(2, gmsh.model.addPhysicalGroup(2, [surface]), "layer")
    box = gmsh.model.mesh.field.add("Box")
    for key, value in (("VIn", h), ("VOut", 3 * h), ("XMin", -1), ("XMax", 7.0),
                       ("YMin", 2.5), ("YMax", DEPTH + 1), ("Thickness", 1.0)):
        gmsh.model.mesh.field.setNumber(box, key, value)
    gmsh.model.mesh.field.setAsBackgroundMesh(box)
    for key in ("MeshSizeExtendFromBoundary", "MeshSizeFromPoints", "MeshSizeFromCurvature"):
        gmsh.option.setNumber(f"Mesh.{key}", 0)
    gmsh.model.mesh.generate(2)
    gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
    gmsh.write(str(path))
    gmsh.finalize()


def loads(directory: Path) -> list[tuple[float, float]]:
    with open(directory / "reactions.csv", newline="") as f:
        return [(float(r["time"]), float(r["F_normal"]) / HALF) for r in csv.DictReader(f)
                if r["boundary"] == "footing"]


def run(cache: Path, h: float, psi: float) -> Path:
    out = cache / "runs" / f"h{h:g}-psi{psi:g}"
    if (out / "reactions.csv").exists():
        return out
    mesh = cache / "meshes" / f"footing-h{h:g}.msh"
    mesh.parent.mkdir(parents=True, exist_ok=True)
    if not mesh.exists():
        make_mesh(mesh, h)
    # A scene per mesh, written once: a file of that name that is not this study's scene
    # (a user's own) is never replaced.
    scene, text = cache / "scenes" / f"footing-h{h:g}.toml", SCENE.replace("MESH", str(mesh))
    if scene.exists() and scene.read_text() != text:
        raise SystemExit(f"{scene} exists and is not this study's scene: use another --cache")
    if not scene.exists():
        scene.parent.mkdir(parents=True, exist_ok=True)
        scene.write_text(text)
    start = time.perf_counter()
    subprocess.run([sys.executable, "run.py", str(scene), "-o", str(out),
                    "--set", f"material.psi={psi}"], check=True, stdout=subprocess.DEVNULL)
    (out / "wall_s.txt").write_text(f"{time.perf_counter() - start:.1f}\n")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, required=True)
    parser.add_argument("--sizes", default="0.1,0.07,0.05")
    parser.add_argument("--psi", default=f"{PHI:g},0")
    args = parser.parse_args()
    sizes = [float(x) for x in args.sizes.split(",")]
    psis = [float(x) for x in args.psi.split(",")]
    print(f"Prandtl N_c(phi = {PHI:g}) = {prandtl(PHI):.2f}")
    print("| psi | h | dofs | q/c at t = 1, 2, 3, 4, 4.4, ..., 6 s | plateau q/c | spread | vs Prandtl | wall s |")
    print("|---|---|---|---|---|---|---|---|")
    for psi in psis:
        for h in sizes:
            out = run(args.cache, h, psi)
            series = loads(out)
            plateau = [q for t, q in series if t >= T_PLATEAU - 1e-9]
            dofs = json.loads((out / "summary.json").read_text()).get("dofs", 0)
            wall = (out / "wall_s.txt").read_text().strip()
            print(f"| {psi:g} | {h:g} | {dofs} | "
                  + ", ".join(f"{q / C:.2f}" for _, q in series)
                  + f" | {plateau[-1] / C:.2f} | {(max(plateau) - min(plateau)) / C:.2f} | "
                  f"{plateau[-1] / C / prandtl(PHI) - 1:+.1%} | {wall} |", flush=True)


if __name__ == "__main__":
    main()
