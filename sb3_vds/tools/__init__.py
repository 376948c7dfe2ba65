"""The run tooling, apart from the library: the training CLI, its options, run directories and checkpoints, method
names, plots and heatmaps. The library never imports it.
"""
