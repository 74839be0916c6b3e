"""The outer problem: a variable-metric (BFGS) descent on a chain's design.

:mod:`~solver.descent.bfgs` holds the BFGS steps and their Python driver,
:mod:`~solver.descent.compiled` the open chains' loop compiled around the same steps and the
Gauss-Newton metric a descent starts from.
"""

from solver.descent.bfgs import OuterResult, bfgs, finite_difference_gradient

__all__ = ["OuterResult", "bfgs", "finite_difference_gradient"]
