"""Contact between the two shells [docs/model.md §3, Eqs. 4-5], one idea per module.

* ``interface``  the lifecycle a scheme drives (``ContactInterface``) and the penalty springs (``PenaltyInterface``)
* ``surface``    one body's facets gathered on every rank, ordered along the surface; the slave points
* ``smooth``     the C1 master surface made of a chain of facets (pure NumPy)
* ``projection`` closest points on a chain of quadratic or smooth facets (its per-point work in C, closest_point.c):
                 ``closest_points``
* ``penalty``    the springs' residual and exact Jacobian per point, in dof terms
* ``pattern``    the Jacobian's sparsity pattern: the form's, enlarged by the node pairs contact couples
"""

from .interface import ContactInterface, PenaltyInterface
from .projection import ClosestPoints, MasterCurve, closest_points

__all__ = ["ClosestPoints", "ContactInterface", "MasterCurve", "PenaltyInterface", "closest_points"]
