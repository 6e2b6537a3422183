"""The plant: the generated blocks composed, and what they do without a controller's design.

The named blocks (track, vehicle, any LTI controller) and their composition (Padé delays
of any order, the complete system (19), the design model ``Plant``), the one place a
closed loop is assembled, the exact-delay and sampled-data evaluators with their
quadrature, and simulation.  It may import ``flexrail.params``, ``flexrail.errors``,
``flexrail.manifest`` and :mod:`flexrail.runtime.model` (the model-folder loader, which
ranks with this room); never ``control``, ``report`` or ``sweep``, never SymPy.
"""
