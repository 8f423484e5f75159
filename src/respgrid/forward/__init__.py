"""The forward-model map: a MAP map of a whole log under p(z | m, x) (``docs/forward-map.md``).

- :mod:`~respgrid.forward.model`: the sensor model's parameters and layouts, the answer
  model's M-step;
- :mod:`~respgrid.forward.kernels`: the E-step in numba;
- :mod:`~respgrid.forward.inference`: :func:`forward_map`, EM from the response grid's map;
- :mod:`~respgrid.forward.map`: :class:`ForwardMap`, the result;
- :mod:`~respgrid.forward.store`: its state files.
"""

from respgrid.forward.inference import forward_map
from respgrid.forward.map import ForwardMap
from respgrid.forward.model import FitReport, ForwardOptions

__all__ = ["FitReport", "ForwardMap", "ForwardOptions", "forward_map"]
