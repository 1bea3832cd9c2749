"""A rectangle [0, width] x [0, height] (plane strain) for compression tests.

Physical groups: the surface `body`; the lines `bottom`, `right`, `top`, `left`.
"""
import gmsh


def build_model(width=0.5, height=1.0, size=0.1):
    gmsh.model.add("block")
    geo = gmsh.model.geo
    corners = [(0.0, 0.0), (width, 0.0), (width, height), (0.0, height)]
    points = [geo.addPoint(x, y, 0.0, size) for x, y in corners]
    lines = [geo.addLine(points[i], points[(i + 1) % 4]) for i in range(4)]
    surface = geo.addPlaneSurface([geo.addCurveLoop(lines)])
    geo.synchronize()
    gmsh.model.addPhysicalGroup(2, [surface], 1)
    gmsh.model.setPhysicalName(2, 1, "body")
    for tag, (line, name) in enumerate(zip(lines, ("bottom", "right", "top", "left")), start=1):
        gmsh.model.addPhysicalGroup(1, [line], tag)
        gmsh.model.setPhysicalName(1, tag, name)
