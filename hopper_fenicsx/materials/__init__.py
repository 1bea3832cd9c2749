"""The constitutive laws behind one declared interface and registry (interface.py): elastic,
Mohr-Coulomb (its return map in NumPy point maths), the Newtonian and mu(I) rate laws.
Nothing here imports dolfinx: a material builds its fields through the form context it is
given."""
