"""semial: semi-supervised active learning with adaptive informative path planning."""
