"""The planner core: worlds, A*, ACO and PFACO; numpy, numba and python-fcl only."""
