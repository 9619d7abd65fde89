"""MPSP (ch. 6) and G-MPSP (ch. 7): the iteration driver, the closed-form update and their batch-
last kernels.
"""
