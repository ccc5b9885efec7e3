"""Mission planning, the paper's Problem 1 (eqs. "info_problem_cost", "info_problem_constraints"):
informative passive relative orbits (orbit assignment), minimum-fuel impulsive transfers in the HCW
relative dynamics (sequential convex programming) and the safe set (docs/planning.md).

Pure model: imports numpy, cvxpy (with the Clarabel solver) and ``swarm_fdir.inspection``; no
I/O, no transport, no logging.
"""
