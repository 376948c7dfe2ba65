"""Value Disagreement Sampling (Zhang, Abbeel, Pinto, NeurIPS 2020): the value ensemble and its callback."""
