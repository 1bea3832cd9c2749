"""Nonlinear and linear solvers and the time loop."""
