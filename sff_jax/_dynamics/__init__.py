"""Models of relative motion (the `Model` interface, Hill-frame models, the inertial truth),
discrete maps, RK steps and simulation.
"""
