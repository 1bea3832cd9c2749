"""Point maths of the materials, vectorised NumPy: nothing here knows meshes or dolfinx."""
