"""A rectangular block lying on a wall inclined at `angle` degrees (descending towards +x).

Physical groups: the surface `body`; the lines `wall` (the contact face on the incline),
`back` (the upper end), `front` (the lower end) and `top`.
"""
import math

import gmsh


def build_model(angle=35.0, length=0.2, height=0.1, size=0.05):
    gmsh.model.add("inclined_block")
    c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    # Unit vectors along the incline (downhill) and normal to it (away from the wall).
    along, up = (c, -s), (s, c)
    corners = [(0.0, 0.0), (length * along[0], length * along[1]),
               (length * along[0] + height * up[0], length * along[1] + height * up[1]),
               (height * up[0], height * up[1])]
    geo = gmsh.model.geo
    points = [geo.addPoint(x, y, 0.0, size) for x, y in corners]
    lines = [geo.addLine(points[i], points[(i + 1) % 4]) for i in range(4)]
    surface = geo.addPlaneSurface([geo.addCurveLoop(lines)])
    geo.synchronize()
    gmsh.model.addPhysicalGroup(2, [surface], 1)
    gmsh.model.setPhysicalName(2, 1, "body")
    for tag, (line, name) in enumerate(zip(lines, ("wall", "front", "top", "back")), start=1):
        gmsh.model.addPhysicalGroup(1, [line], tag)
        gmsh.model.setPhysicalName(1, tag, name)
