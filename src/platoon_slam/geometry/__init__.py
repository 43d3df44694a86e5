"""SE(2)/SE(3) functions on plain numpy arrays (poses (3,3)/(4,4), stacks (N,3,3)/(N,4,4))."""
