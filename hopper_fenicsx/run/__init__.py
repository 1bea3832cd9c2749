"""run_scene: one scene from its mesh to its outputs."""
