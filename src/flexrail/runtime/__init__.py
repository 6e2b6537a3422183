"""The numeric runtime: numpy, scipy, python-control, matplotlib.  Never imports SymPy.

It loads a generated model (:mod:`~flexrail.runtime.model`) and works in four rooms whose
imports go one way, report -> control -> plant and sweep -> the others:
:mod:`~flexrail.runtime.plant` (blocks, evaluators, simulation),
:mod:`~flexrail.runtime.control` (synthesis, design, discretisation, export),
:mod:`~flexrail.runtime.report` (tables, figures, comfort) and
:mod:`~flexrail.runtime.sweep` (the operating envelope).  See ``docs/architecture.md``.
"""
