"""Numerical building blocks shared by the solvers, apart from any one method."""
