"""The scene language: a TOML file into frozen dataclasses, its expressions and the geometry's
parameters."""
