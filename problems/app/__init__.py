"""The ``gbr`` application: the command line, its runner, outputs, plots, comparisons, reproduction and benchmarks."""
