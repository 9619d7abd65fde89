"""Feedback designs: CARE, SDC factorisations, LQR, SDRE, finite-time SDRE and LQR + NN (chapters
4, 5, 8).
"""
