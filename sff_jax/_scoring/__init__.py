"""What every method returns (`Solution`) and how a control history is scored on the truth
plant: the layer the methods build on, below `_control`, `_static_programming` and `_solve`."""
