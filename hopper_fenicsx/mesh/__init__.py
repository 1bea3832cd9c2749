"""Meshes: gmsh geometries and the mesh files a scene names."""
