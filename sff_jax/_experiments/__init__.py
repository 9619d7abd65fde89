"""Studies built on the library (the chapter-8 comparison, the optax design study); not part of the
core.
"""
