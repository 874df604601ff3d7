"""Limits shared by the spec loader and the signals built in Python (no imports: the
signals must not pull in the unit registry)."""

#: Largest |SI value| a spec field or a signal may hold: far beyond any mechanism, and small
#: enough that squares, cubes and fourth powers of it (inertias, beam sections) stay finite doubles.
MAX_MAGNITUDE = 1e50
