"""The operating-envelope sweep (``flexrail sweep``).

One point (plan and evaluation), the engines that run the points (a process pool or
Dask), the results table and its resume, and the sweep's figures.  It sits on top of the
runtime: it may import ``control``, ``plant`` and ``report``; nothing in the runtime
imports it.
"""
