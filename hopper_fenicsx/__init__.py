"""hopper-fenicsx: viscous-plastic granular flow in a bin-hopper with FEniCSx."""
