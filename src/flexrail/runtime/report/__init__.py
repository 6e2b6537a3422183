"""The report: what ``flexrail run`` and ``flexrail track-report`` show.

The passive-versus-active comparison (Tables III-IV), its text tables and figures, the
ride-comfort indices, the track report of the Padé delays and the model summary.  It may
import ``control`` and ``plant``; never ``sweep``.  Figures stay here, out of the numerics.
"""
