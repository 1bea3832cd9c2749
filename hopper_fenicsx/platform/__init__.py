"""What differs between machines: dolfinx 0.5 against 0.9 (compat) and the BLAS in use."""
