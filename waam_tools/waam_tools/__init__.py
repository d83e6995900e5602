"""The `waam` command line and its jobs on top of the node packages: bring-up of the
graph, build goals, campaigns, training, in-process closed-loop runs, replay, reports and
benchmarks."""
