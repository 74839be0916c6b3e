"""The synthesis run: a request's task, its starts and seeds, the nested optimisation of each
start, and the report of a design: its bounds, defects and motion.

- :mod:`~solver.synthesis.schema`: the request models the CLI, the service and the worker share;
- :mod:`~solver.synthesis.task`: a request as numbers, and its nested objective;
- :mod:`~solver.synthesis.starts`: where starts begin (guesses, exact and algebraic seeds, random);
- :mod:`~solver.synthesis.multistart`: one start's descent, and the run of all of them;
- :mod:`~solver.synthesis.bounds`, :mod:`~solver.synthesis.defects`: what a design may be, and
  whether it can be built and driven;
- :mod:`~solver.synthesis.report`, :mod:`~solver.synthesis.evaluate`,
  :mod:`~solver.synthesis.motion`: what a user reads of a design.
"""

__all__: list[str] = []  # its modules are imported by name; the package itself exports nothing
