"""The paper's experiment reproduced against ground truth (section 5, Figure 2), and the demo.

- :mod:`~respgrid.experiments.study`: simulate runs, build every method's map, score them;
- :mod:`~respgrid.experiments.claims`: each of the paper's claims as a numeric check;
- :mod:`~respgrid.experiments.demo`: ``respgrid demo``: figures, ``metrics.json`` and ``report.md``.
"""
