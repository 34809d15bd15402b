"""Optimal control: problems as data, multiple shooting with compiled derivatives, IPOPT.

    from quadopt.ocp import solve
    sol = solve("hop")            # a name in problems/ or a path to a .toml file
    sol.final_time_s, sol.energy_J, sol.max_resimulation_error_m, sol.open_loop_drift_m
    sol.save("out/hop")           # solution.npz, states.csv, inputs.csv, summary.json
"""

from .acceptance import resimulate
from .grid import SegmentedGrid, UniformGrid
from .ipopt import IPOPT_OPTIONS
from .solution import Solution, atomic_write
from .solve import Problem, build_problem, solve
from .spec import ProblemSpec, list_problems, load_problem, parse_problem
from .transcription import Layout, Transcription

__all__ = ["IPOPT_OPTIONS", "Layout", "SegmentedGrid", "UniformGrid", "Problem", "ProblemSpec", "Solution", "Transcription", "atomic_write",
           "build_problem", "list_problems", "load_problem", "parse_problem", "resimulate", "solve"]
