"""Differentiating solves: implicit (KKT) and unrolled adjoints, finite-difference checks, gradient
reports.
"""
